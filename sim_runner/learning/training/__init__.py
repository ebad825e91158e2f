"""Training the value function: the frozen trunk's features, offline Q-learning of the head, the
end-to-end ``train`` pipeline, and the branching study of why Q-learning is used."""
