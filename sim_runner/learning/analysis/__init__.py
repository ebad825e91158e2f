"""Looking at a trained model: value maps over a house, the direction probe, and the panoramas
the server checks its model runtimes on."""
