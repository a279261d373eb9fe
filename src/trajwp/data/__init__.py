"""Data: connectivity graphs, R2R-style episodes and instructions, datasets."""
