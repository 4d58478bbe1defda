"""Reports on output bags: what was estimated, how certain, and (with ground truth) how right."""
