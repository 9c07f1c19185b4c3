"""Floor 2 of dexwarp: learning, on torch (and gymnasium for ``gym_env``).

``encoder`` (the frozen PointNet encoder, ``dexwarp pretrain-encoder``), ``policy``, ``ppo``, ``checkpoint``
(checkpoint and model files), ``train`` (``dexwarp train``, ``dexwarp export-model``), ``evaluate``
(``dexwarp eval``) and ``gym_env`` (the Gymnasium environments). Modules here import from ``dexwarp_rs.core``,
``dexwarp_rs.data`` and this floor, never from ``dexwarp_rs.fidelity``.
"""
