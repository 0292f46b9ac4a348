"""aodjax: active vision in pure JAX (TAM, the history-based AOD network, DQL on GERMS)."""

__version__ = "0.1.0"
