"""The HTTP layer: routes decode, validate, call the algorithms and encode; nothing more."""
