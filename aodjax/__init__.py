"""aodjax: active vision in pure JAX (TAM, the history-based AOD network, DQL on GERMS).

`aodjax.make(name, **options) -> (env, params)` and `aodjax.registered()`: the environments by name
(aodjax/registry.py), imported on first use so that `import aodjax` stays light."""

__version__ = "0.1.0"


def make(name: str, **options):
    from aodjax.registry import make as make_env
    return make_env(name, **options)


def registered() -> tuple[str, ...]:
    from aodjax.registry import registered as names
    return names()
