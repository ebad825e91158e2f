"""Value learning from videos: synthetic tours, pseudo-labels and offline Q-learning."""
