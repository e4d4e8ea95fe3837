"""Pieces the benchmark scripts share; each script imports these and no other script."""
