"""dexwarp: learn dexterous grasp motions by warping one demonstration.

The numerical core is the Rust extension ``dexwarp_rs._native`` (warp kernels and the batched rapier
rollout of the LinkerHand O6 grasp-and-lift task); this package adds data loading, one-step PPO,
the command-line tools and the MuJoCo cross-check.
"""

from ._native import *  # noqa: F401,F403
from ._native import __version__  # noqa: F401
