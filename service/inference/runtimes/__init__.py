"""The model runtimes: a normalised batch in, Q-values out, computed one of four ways.

- ``names``: the runtime names (standard library only: the harness imports it without torch);
- ``base``: the seam every runtime implements (``ModelRuntime``) and what they share;
- ``torch_cpu``: fp32 torch, the reference, and bf16 torch; ``onnx_cpu``: fp32 ONNX Runtime;
  ``int8``: ONNX Runtime's static INT8 quantization;
- ``build``: the runtime a name names; ``auto``: measure them and pick (``VLV_RUNTIME=auto``),
  with ``agreement`` (does a runtime score as fp32 does) and ``cpu`` (what this CPU computes
  fast); ``choice``: a name, ``auto`` included, to a started runtime and why it serves.

Nothing is imported here, so that importing ``names`` loads no torch.
"""
