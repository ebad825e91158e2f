"""Videos as training data: reading a video's frames, a detector's output for them, ingesting
both into a tours dataset, exporting rendered tours as videos, and codec round trips."""
