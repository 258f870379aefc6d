"""humanx-jax: real-time physically plausible two-person interaction in JAX and MuJoCo-MJX."""

__version__ = "0.1.0"
