"""From a loaded network to served values: the runtimes that run it (``runtimes/``), the
dynamic batcher that merges concurrent requests (``batching``), and the value model the routes
call (``value_model``), loaded from a checkpoint by ``loading``.

Nothing is imported here, so ``service.inference.runtimes.names`` stays importable without
torch (the evaluation harness offers the runtime names on its own Python).
"""
