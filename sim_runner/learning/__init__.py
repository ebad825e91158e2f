"""Value learning from videos: synthetic tours, pseudo-labels and offline Q-learning.

By stage: tours/ (the synthetic walkthroughs and their dataset), videos/ (real videos and a
detector's output as such a dataset), labels/ (pseudo-actions, reward rules, transitions),
training/ (the frozen trunk's features, Q-learning, the ``train`` pipeline), analysis/ (value
maps, the direction probe, runtime panoramas). Shared by them: formats.py (the files' conventions),
house_views.py (the houses a stage draws views from) and rows.py (dataclasses of per-item arrays).
"""
