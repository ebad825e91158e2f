"""Pseudo-labels: the inverse model's actions and the reward rule's rewards, which turn a tours
dataset into Q-learning transitions."""
