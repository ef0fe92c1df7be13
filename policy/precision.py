"""The matmul precisions of the TD3 learning step (``TD3Config.hidden_matmul``), in a module
of their own so that the command line can offer them without importing torch."""

HIDDEN_MATMULS = ("float32", "bfloat16")
"""float32: every product in fp32. bfloat16: the hidden-to-hidden layers' products with
bf16 operands (fp32 accumulation, results rounded to bf16); see :mod:`policy.td3`."""
