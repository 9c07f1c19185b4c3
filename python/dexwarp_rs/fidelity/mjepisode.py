"""The rapier engine's episode protocol in MuJoCo: one ``Episode`` run in its scene (``mjmodel``).

The episode protocol (``run_episode``) is the engine's (docs/architecture.md, task-spec §6, §12): hand set
to the reset targets with zero velocity, ``steps_before_object`` physics steps with the object parked far
away, the object placed where the engine places it, ``warmup_steps`` physics steps holding the reset targets,
then each plan frame as the target of ``steps_per_control`` physics steps, the success latch updated after each
(and once at control step 0). MuJoCo's warning counters are read after every physics step: an auto-reset (bad
qacc/qpos/qvel) or a non-finite state ends the episode as diverged (status 1), which counts as a failed episode.
Under the quirk ``object_asset_damping`` each physics step ends with Isaac Gym's object angular damping and spin
cap, as the rapier scene's steps do (``MujocoScene.physics_step``).

Only the physics and this loop are Python's. The task's rules are the engine's, called on the scene's
``engine`` (a ``_native.Engine``): the joint targets of a command (``joint_targets``), the spawn position
(``spawn_position``), the latched success flag (``update_success``) and the held rule (``held``), exactly as
the rapier episodes apply them. The loop itself is restated on purpose (MuJoCo steps it); its step count is
checked against ``engine.episode_steps`` at the end of every episode, and tests/test_mujoco_rules.py checks the
loop against the engine and the rapier rollout on random plans.

``Episode`` is one episode as both engines run it; ``mujoco_scene`` builds its scene and ``run_scene`` runs it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import _native
from ..data import graspm3
from ..data.objects import ObjectSet
from .mjmodel import NOSLIP_ITERATIONS, HandSpec, TaskParams, build_model, finite_array, import_mujoco, rotation_wxyz

_WARNINGS_FATAL = ("mjWARN_BADQACC", "mjWARN_BADQPOS", "mjWARN_BADQVEL")
_WARNINGS_REPORTED = _WARNINGS_FATAL + ("mjWARN_CONTACTFULL", "mjWARN_CNSTRFULL", "mjWARN_INERTIA")


@dataclass(frozen=True)
class Episode:
    """One episode as both engines run it: an object of the set, its scale / rotation / mass / friction, the
    reset command and the plan (L, 12). ``traj_index``: the trajectory's index in its GraspM3 file (the key of
    Isaac's labels), None for episodes not replayed from one."""

    label: str
    object_index: int
    scale: float
    rotation: np.ndarray
    reset_command: np.ndarray
    plan: np.ndarray
    mass: float
    friction: float
    traj_index: int | None = None


class MujocoScene:
    """A built MuJoCo scene with the index maps the protocol needs (hand joints, drives, object) and the
    rapier ``engine`` whose rules the protocol applies.

    ``hand_desc`` and ``task_config`` default to ``engine.describe_hand()`` and ``engine.task_config()``; a
    caller that has them already passes them (a test may pass another hand: the scene's physics never calls
    the engine, only ``run_episode`` does, which then needs the engine's hand)."""

    def __init__(
        self,
        model,
        engine: _native.Engine,
        hand_desc: dict[str, Any] | None = None,
        task_config: dict[str, Any] | None = None,
    ):
        mujoco = import_mujoco()
        self.mujoco = mujoco
        self.model = model
        self.engine = engine
        self.data = mujoco.MjData(model)
        self.spec = HandSpec.parse(engine.describe_hand() if hand_desc is None else hand_desc)
        self.params = TaskParams.from_config(engine.task_config() if task_config is None else task_config)
        m = model
        self.qadr = np.array([m.jnt_qposadr[m.joint(f"hand/{j.name}").id] for j in self.spec.joints])
        self.dadr = np.array([m.jnt_dofadr[m.joint(f"hand/{j.name}").id] for j in self.spec.joints])
        self.kp = np.array([j.stiffness for j in self.spec.joints])
        self.kd = np.array([j.damping for j in self.spec.joints])
        self.max_force = np.array([j.max_force for j in self.spec.joints])
        obj_joint = m.joint("object")
        self.obj_qadr = int(m.jnt_qposadr[obj_joint.id])
        self.obj_dadr = int(m.jnt_dofadr[obj_joint.id])
        self.obj_body = int(m.body("object").id)
        self._obj_com = np.array(m.body_ipos[self.obj_body])  # in the body frame
        p = self.params
        self._spin_decay = 1.0 / (1.0 + p.object_angular_damping * p.physics_dt)
        self._asset_damping = self._spin_decay != 1.0 or math.isfinite(p.object_max_angular_velocity)
        self.palm_body = int(m.body(f"hand/{self.spec.palm_link['name']}").id)
        root = m.body(f"hand/{self.spec.links[0]['name']}").id
        self.hand_bodies = [b for b in range(m.nbody) if self._is_under(b, root) and b != root]
        hand_set = set(self.hand_bodies) | {root}
        self.geom_is_hand = np.array([m.geom_bodyid[g] in hand_set for g in range(m.ngeom)])
        self.geom_is_object = np.asarray(m.geom_bodyid == self.obj_body)
        self.hand_geoms = [int(g) for g in np.flatnonzero(self.geom_is_hand)]
        self.object_geoms = [int(g) for g in np.flatnonzero(self.geom_is_object)]
        # actuator parameter views, written once per MuJoCo step by the effort clamp
        self._gain = m.actuator_gainprm[:, 0]
        self._bias_p = m.actuator_biasprm[:, 1]
        self._bias_d = m.actuator_biasprm[:, 2]
        self._warn_ids = {name: int(getattr(mujoco.mjtWarning, name)) for name in _WARNINGS_REPORTED}
        self.mj_steps = 0

    def _is_under(self, body: int, root: int) -> bool:
        m = self.model
        while body != 0:
            if body == root:
                return True
            body = int(m.body_parentid[body])
        return False

    # ---- state access -------------------------------------------------------------------------------
    def palm_pose(self) -> np.ndarray:
        """Hand base link pose (x, y, z, qx, qy, qz, qw)."""
        d = self.data
        q = d.xquat[self.palm_body]
        return np.concatenate([d.xpos[self.palm_body], [q[1], q[2], q[3], q[0]]])

    def object_pose(self) -> np.ndarray:
        q = self.data.qpos[self.obj_qadr : self.obj_qadr + 7]
        return np.array([q[0], q[1], q[2], q[4], q[5], q[6], q[3]])

    def joint_pos(self) -> np.ndarray:
        return self.data.qpos[self.qadr].copy()

    def _hand_object_contacts(self) -> np.ndarray:
        """Indices (into ``data.contact``) of the current contacts between a hand geom and an object geom."""
        geom = self.data.contact.geom[: self.data.ncon]
        a, b = geom[:, 0], geom[:, 1]
        hit = (self.geom_is_hand[a] & self.geom_is_object[b]) | (self.geom_is_hand[b] & self.geom_is_object[a])
        return np.flatnonzero(hit)

    def touching_hand(self) -> bool:
        """Whether a hand collider is within the task's ``touch_distance`` of the object. ``mj_geomDistance``
        returns its ``distmax`` for anything farther, so it looks 1 mm beyond, as the engine does (scene.rs
        ``object_touches_hand``). A contact counts by its distance: under ``contact_offset_per_shape`` MuJoCo
        keeps contacts up to 4 mm apart, beyond the touch distance."""
        d = self.data
        contacts = self._hand_object_contacts()
        if len(contacts) and float(np.min(d.contact.dist[: d.ncon][contacts])) <= self.params.touch_distance:
            return True
        reach = self.params.touch_distance
        fromto = np.zeros(6)
        for g_hand in self.hand_geoms:
            for g_obj in self.object_geoms:
                if self.mujoco.mj_geomDistance(self.model, d, g_hand, g_obj, reach + 1e-3, fromto) <= reach:
                    return True
        return False

    def hand_object_contact(self) -> tuple[float, float]:
        """Hand–object contact now: (total normal force in N, deepest penetration in m ≥ 0), as the engine's
        ``trace_contact`` (scene.rs ``hand_object_contact``): per (hand geom, object geom) pair the magnitude
        of the summed normal forces, summed over the pairs; contacts MuJoCo keeps in the detection gap (quirk
        ``contact_offset_per_shape``) are inactive and count with penetration 0 and no force."""
        m, d = self.model, self.data
        per_pair: dict[tuple[int, int], np.ndarray] = {}
        depth = 0.0
        f6 = np.zeros(6)
        for c in self._hand_object_contacts().tolist():
            con = d.contact[c]
            g1, g2 = int(con.geom1), int(con.geom2)
            depth = max(depth, -float(con.dist))
            self.mujoco.mj_contactForce(m, d, c, f6)
            normal = f6[0] * np.asarray(con.frame[:3])  # contact frame row 0 is the normal
            key = (min(g1, g2), max(g1, g2))
            per_pair[key] = per_pair.get(key, 0.0) + normal
        return float(sum(np.linalg.norm(v) for v in per_pair.values())), depth

    def warnings(self) -> dict[str, int]:
        return {
            name: int(self.data.warning[i].number) for name, i in self._warn_ids.items() if self.data.warning[i].number
        }

    # ---- stepping -----------------------------------------------------------------------------------
    def reset(self, joint_targets: np.ndarray) -> None:
        """Hand joints at ``joint_targets`` with zero velocity, object parked, all warnings cleared, and the
        link damping projected on the joint space at this configuration."""
        mujoco = self.mujoco
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self._gain[:] = self.kp
        self._bias_p[:] = -self.kp
        self._bias_d[:] = -self.kd
        d.qpos[self.qadr] = joint_targets
        d.ctrl[:] = joint_targets
        mujoco.mj_forward(m, d)
        m.dof_damping[self.dadr] = self._link_damping_diagonal()[self.dadr]
        self.mj_steps = 0

    def _link_damping_diagonal(self) -> np.ndarray:
        """diag Σ_links Jᵀ diag(c_lin·m·I₃, c_ang·I) J at the current configuration (module docstring), as
        the engine computes it at the reset pose (scene.rs)."""
        mujoco = self.mujoco
        m, d = self.model, self.data
        c_lin, c_ang = self.spec.link_linear_damping, self.spec.link_angular_damping
        jacp = np.zeros((3, m.nv))
        jacr = np.zeros((3, m.nv))
        diag = np.zeros(m.nv)
        for b in self.hand_bodies:
            mujoco.mj_jacBodyCom(m, d, jacp, jacr, b)
            rot = d.ximat[b].reshape(3, 3)
            inertia_w = rot @ np.diag(m.body_inertia[b]) @ rot.T
            diag += c_lin * m.body_mass[b] * np.sum(jacp * jacp, axis=0)
            diag += c_ang * np.einsum("in,ij,jn->n", jacr, inertia_w, jacr)
        return diag

    def place_object(self, pos: np.ndarray, quat_wxyz: np.ndarray) -> None:
        d = self.data
        d.qpos[self.obj_qadr : self.obj_qadr + 3] = pos
        d.qpos[self.obj_qadr + 3 : self.obj_qadr + 7] = quat_wxyz
        d.qvel[self.obj_dadr : self.obj_dadr + 6] = 0.0
        self.mujoco.mj_forward(self.model, self.data)

    @property
    def substeps(self) -> int:
        """MuJoCo steps per physics step: the task's ``physics_dt`` over the model's own time step
        (``MJ_SUBSTEPS`` as built; a caller may refine ``model.opt.timestep`` to a divisor of it)."""
        ratio = self.params.physics_dt / float(self.model.opt.timestep)
        n = round(ratio)
        if n < 1 or abs(ratio - n) > 1e-6 * n:
            raise ValueError(
                f"model.opt.timestep {self.model.opt.timestep!r} does not divide the physics step "
                f"{self.params.physics_dt!r}"
            )
        return n

    def physics_step(self, targets: np.ndarray) -> str:
        """One physics step (``substeps`` MuJoCo steps) towards ``targets``, then the object's asset damping under
        its quirk (``_damp_object_spin``); returns "" or why it diverged."""
        mujoco = self.mujoco
        m, d = self.model, self.data
        d.ctrl[:] = targets
        kp, kd, fmax = self.kp, self.kd, self.max_force
        clamp = self.params.drive_effort_limits
        substeps = self.substeps
        for _ in range(substeps):
            if clamp:
                # Effort limit: scale each drive's gains so its force at the current state is at most fmax.
                tau = kp * (targets - d.qpos[self.qadr]) - kd * d.qvel[self.dadr]
                s = np.minimum(1.0, fmax / np.maximum(np.abs(tau), 1e-300))
                self._gain[:] = kp * s
                self._bias_p[:] = -kp * s
                self._bias_d[:] = -kd * s
            mujoco.mj_step(m, d)
        self.mj_steps += substeps
        if self._asset_damping:
            self._damp_object_spin()
        for name in _WARNINGS_FATAL:
            if d.warning[self._warn_ids[name]].number:
                return f"MuJoCo warning {name} (auto-reset) at step {self.mj_steps}"
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            return f"non-finite state at MuJoCo step {self.mj_steps}"
        return ""

    def _damp_object_spin(self) -> None:
        """Isaac Gym's object asset damping (quirk ``object_asset_damping``) at the end of a physics step, as the
        rapier scene applies it (scene.rs ``place_object``, ``cap_object_spin``): the angular velocity divided by
        1 + c·dt (PhysX's and rapier's damping is a rate, independent of the inertia), then scaled down to
        ``max_angular_velocity`` if faster, keeping its axis.

        Applied to the state, per physics step, because that is exact: MuJoCo's joint damping is a torque −d·q̇
        on the free joint's rotational dofs, which are the body frame's axes, not the object's principal axes, so
        no diagonal ``dof_damping`` equals c × the inertia; and MuJoCo would apply it every MuJoCo step. The
        centre of mass keeps its velocity, as in rapier (whose linear velocity is the com's; MuJoCo's free joint
        moves the body origin). A non-finite spin is left to the divergence check."""
        d = self.data
        a = self.obj_dadr
        w = d.qvel[a + 3 : a + 6].copy()  # body frame
        speed = math.sqrt(float(w @ w))
        if not (math.isfinite(speed) and speed > 0.0):
            return
        s = self._spin_decay
        cap = self.params.object_max_angular_velocity
        if speed * s > cap:
            s = cap / speed
        if s == 1.0:
            return
        quat = d.qpos[self.obj_qadr + 3 : self.obj_qadr + 7]
        quat = quat / np.linalg.norm(quat)
        w_world, com_world = np.zeros(3), np.zeros(3)
        self.mujoco.mju_rotVecQuat(w_world, w, quat)
        self.mujoco.mju_rotVecQuat(com_world, self._obj_com, quat)
        d.qvel[a : a + 3] += (1.0 - s) * np.cross(w_world, com_world)  # v_origin = v_com − ω × r
        d.qvel[a + 3 : a + 6] = s * w


def run_episode(
    scene: MujocoScene,
    reset_command: np.ndarray,
    plan: np.ndarray,
    *,
    spawn_min_z: float,
    rotation: np.ndarray,
    record: bool = False,
) -> dict[str, Any]:
    """One episode of the engine's protocol in MuJoCo; returns the rapier engine's result fields (one row).

    ``plan`` is (L, 12): each row is the absolute command of one control step. ``spawn_min_z`` is the lowest
    z of the rotated, scaled surface samples (``graspm3.spawn_min_z``), ``rotation`` the object rotation.
    """
    p = scene.params
    engine = scene.engine
    ncmd = _native.NUM_COMMANDS
    reset_command = finite_array("reset_command", reset_command, (ncmd,))
    plan = np.asarray(plan, dtype=float)
    if plan.ndim != 2 or plan.shape[1] != ncmd:
        raise ValueError(f"plan: expected shape (L, {ncmd}), got {plan.shape}")
    if not np.all(np.isfinite(plan)):
        raise ValueError("plan: contains non-finite values")
    if not math.isfinite(spawn_min_z):
        raise ValueError(f"spawn_min_z: expected a finite number, got {spawn_min_z!r}")
    quat = rotation_wxyz(rotation)
    reset_targets = engine.joint_targets(reset_command)
    plan_targets = engine.joint_targets(plan)
    if reset_targets.shape != (len(scene.spec.joints),):
        raise ValueError(
            f"the engine's joint targets are for {reset_targets.shape[0]} joints, the scene's hand has "
            f"{len(scene.spec.joints)}: run_episode needs the scene of the engine's own hand"
        )

    def latch(flag: bool, pos: np.ndarray) -> bool:
        return bool(engine.update_success(np.array([flag]), pos[None])[0])

    trace: dict[str, list[np.ndarray]] = {
        "trace_palm_pose": [],
        "trace_obj_pose": [],
        "trace_joint_pos": [],
        "trace_contact": [],
    }
    out: dict[str, Any] = {
        "success": False,
        "held": False,
        "success_step": -1,
        "max_lift": 0.0,
        "final_lift": math.nan,
        "settled_pos": np.full(3, np.nan),
        "palm_pose0": np.full(7, np.nan),
        "obj_pose0": np.full(7, np.nan),
        "steps": 0,
        "status": 0,
        "status_reason": "",
    }

    def advance(targets: np.ndarray, n: int) -> bool:
        for _ in range(n):
            out["steps"] += 1
            reason = scene.physics_step(targets)
            if reason:
                # a diverged episode is a failed episode: the auto-reset state means nothing
                out.update(status=1, status_reason=reason, success=False, held=False)
                return False
        return True

    def snapshot() -> None:
        if record:
            trace["trace_palm_pose"].append(scene.palm_pose())
            trace["trace_obj_pose"].append(scene.object_pose())
            trace["trace_joint_pos"].append(scene.joint_pos())
            trace["trace_contact"].append(np.array(scene.hand_object_contact()))

    scene.reset(reset_targets)
    ok = advance(reset_targets, p.steps_before_object)
    if ok:
        scene.place_object(engine.spawn_position(spawn_min_z), quat)
        ok = advance(reset_targets, p.warmup_steps)
    if ok:
        settled = scene.object_pose()[:3].copy()
        out.update(settled_pos=settled, palm_pose0=scene.palm_pose(), obj_pose0=scene.object_pose())
        snapshot()
        flag = latch(False, settled)  # control step 0, as the engine (rollout.rs)
        out["success_step"] = 0 if flag else -1
        for t, targets in enumerate(plan_targets, start=1):
            if not advance(targets, p.steps_per_control):
                break
            pos = scene.object_pose()[:3]
            flag = latch(flag, pos)
            if flag and out["success_step"] < 0:
                out["success_step"] = t
            out["max_lift"] = max(out["max_lift"], float(pos[2] - settled[2]))
            snapshot()
        else:
            final_lift = float(scene.object_pose()[2] - settled[2])
            touching = scene.touching_hand()
            out.update(
                success=flag,
                final_lift=final_lift,
                held=bool(engine.held(np.array([final_lift]), np.array([touching]))[0]),
            )
            if out["steps"] != engine.episode_steps(len(plan)):  # the restated loop against the engine's count
                raise RuntimeError(
                    f"run_episode took {out['steps']} physics steps, the engine's episode of "
                    f"{len(plan)} frames takes {engine.episode_steps(len(plan))}"
                )
    final = scene.object_pose()
    out.update(
        final_obj_pos=final[:3].copy(),
        final_obj_quat=final[3:].copy(),
        mj_steps=scene.mj_steps,
        warnings=scene.warnings(),
    )
    if record:
        out.update({k: np.array(v) for k, v in trace.items()})
    return out


def mujoco_scene(
    engine: _native.Engine,
    objects: ObjectSet,
    episode: Episode,
    *,
    noslip_iterations: int = NOSLIP_ITERATIONS,
    hand_desc: dict[str, Any] | None = None,
    task_config: dict[str, Any] | None = None,
) -> MujocoScene:
    """The episode's MuJoCo scene (``objects`` is the ``objects.ObjectSet`` the engine simulates;
    ``hand_desc`` / ``task_config``: the engine's, when the caller has them already)."""
    hand_desc = engine.describe_hand() if hand_desc is None else hand_desc
    task_config = engine.task_config() if task_config is None else task_config
    model = build_model(
        hand_desc,
        task_config,
        objects.pieces[episode.object_index],
        episode.scale,
        episode.rotation,
        episode.mass,
        episode.friction,
        combine_friction=engine.combine_friction,
        noslip_iterations=noslip_iterations,
    )
    return MujocoScene(model, engine, hand_desc, task_config)


def run_scene(scene: MujocoScene, objects: ObjectSet, episode: Episode, record: bool = False) -> dict[str, Any]:
    """``episode`` in its built MuJoCo ``scene`` (``mujoco_scene``, possibly adjusted by the caller)."""
    min_z = graspm3.spawn_min_z(objects.surface_points[episode.object_index], episode.rotation, episode.scale)
    return run_episode(
        scene, episode.reset_command, episode.plan, spawn_min_z=float(min_z), rotation=episode.rotation, record=record
    )
