"""numpy oracles of the product's compiled kernels (tests only)."""
