"""Floor 2 of dexwarp: how faithful the rapier engine is (numpy, and MuJoCo where a module needs it).

``replay`` (``dexwarp replay``, the challenge's demo filter) and ``grasp_stats`` (in-grasp statistics) need no
MuJoCo; ``mjmodel`` (the MuJoCo model of an episode's scene), ``mjepisode`` (the episode protocol in MuJoCo),
``mujoco_cache``, ``crosscheck`` (``dexwarp crosscheck``) and ``render`` (``dexwarp render``) import it when they
run it. Modules here import from ``dexwarp_rs.core``, ``dexwarp_rs.data`` and this floor, never from
``dexwarp_rs.learn``; importing this package imports nothing.
"""
