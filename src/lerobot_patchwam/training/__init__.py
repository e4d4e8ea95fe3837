"""What training checks and samples: the checks before and during training, window subsampling,
and training on several processes."""
