"""Floor 1 of dexwarp: files, objects, demonstrations and the one episode pipeline (numpy; trimesh and coacd
only inside the functions that read or decompose meshes).

``graspm3`` (GraspM3 trajectories, meshdata, labels, traces), ``objects`` (object sets), ``shapes`` (the built-in
objects' generator), ``scripted`` (scripted grasp candidates), ``demo`` (demo files, verification, picking),
``episodes`` (observe → warp → rollout: what training, evaluation and the Gymnasium environments all run) and
``pick_demo`` (``dexwarp pick-demo``). Modules here import from ``dexwarp_rs.core`` and this floor only.
"""
