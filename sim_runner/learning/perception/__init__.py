"""Perception pretraining: an object-aware ResNet-18 trunk learned from the embedded simulator.

The value's trunk is frozen during Q-learning, so what it can tell apart is what the value can
see. A seeded random trunk sees paint (colours, textures); this package trains the project's
ResNet-18 to name the furniture kinds in each cell of its output grid (and, optionally, how far
each cell is), on frames of the train houses only, with labels read from the simulator's
semantic grid. Room types, values and navigation never enter its labels.

- labels: per-pixel furniture kinds of a rendered frame, and per-cell shares and depth;
- frames: seeded views at navigable points of a split's houses, cached to a file;
- model: the trunk with its per-cell heads, and the colour and flip augmentations;
- training: the supervised loop (BCE on kinds, smooth L1 on log depth, Adam);
- linear_probe: how well frozen features tell kinds apart in val houses (mean AP, AUC);
- weights: the trunk file format, and reading it or torchvision's ResNet-18 state dict;
- pipeline: the ``train-trunk`` command's run, end to end, with its report.
"""
