"""Synthetic tours, the pipeline's first stage: the walker that records them in the embedded (or
Habitat) houses, the worlds it walks in, and the tours dataset it writes and reads back."""
