"""Floor 0 of dexwarp: what every other part stands on, with numpy as its only third-party import.

``paths`` (where data, assets and the cache are), ``config`` (the typed TOML ``RunConfig``, every constant of the
method named once) and ``engine`` (the Python face of ``_native.Engine``: ``make_engine``, ``Batch``,
``rollout_chunks``). Modules here import only ``dexwarp_rs._native`` and each other.
"""
