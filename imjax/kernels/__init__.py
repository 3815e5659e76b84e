"""Hand-fused kernels (Pallas) for the GPU, with the plain-JAX code of imjax/core and systems as reference."""
