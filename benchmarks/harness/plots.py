"""Figures: success axes and saving a figure (matplotlib, imported when a figure is drawn)."""

from __future__ import annotations


def success_axes(ax, xlabel: str, legend_size: float | None = None) -> None:
    """Label a success-rate plot: ``xlabel`` against success in percent."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel("success (%)")
    ax.set_ylim(-5, 105)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=legend_size)


def save_figure(fig, path, dpi: int = 120) -> None:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
