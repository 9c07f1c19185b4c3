"""Type stubs of the Rust extension ``dexwarp_rs._native`` (crates/pyglue). Arrays are float64 on output;
inputs accept any real dtype. Quaternions are xyzw; Euler angles are intrinsic XYZ (R = Rx·Ry·Rz)."""

from typing import Any

import numpy as np
import numpy.typing as npt

__version__: str

ArrayLike = npt.ArrayLike
F64 = npt.NDArray[np.float64]

def euler_xyz_to_matrix(angles: ArrayLike) -> F64: ...
def matrix_to_euler_xyz(R: ArrayLike) -> F64: ...
def nearest_euler_xyz(angles: ArrayLike, previous: ArrayLike) -> F64: ...
def euler_xyz_to_quat(angles: ArrayLike) -> F64: ...
def quat_to_euler_xyz(quat: ArrayLike) -> F64: ...
def warp_plan(
    demo_actions: ArrayLike,
    demo_object_pos: ArrayLike,
    lift_onset: int,
    wrist_offset: ArrayLike,
    action: ArrayLike,
    object_pos: ArrayLike,
    reset_command: ArrayLike,
) -> F64: ...
def warp_plans(
    demo_actions: ArrayLike,
    demo_object_pos: ArrayLike,
    lift_onset: int,
    wrist_offset: ArrayLike,
    actions: ArrayLike,
    object_pos: ArrayLike,
    reset_command: ArrayLike,
    num_threads: int | None = None,
) -> tuple[F64, npt.NDArray[np.int64]]: ...
def default_task_config(profile: str = "physical") -> dict[str, Any]: ...

class Engine:
    def __init__(self, hand_urdf: str, config_json: str = "{}") -> None: ...
    def register_object(self, name: str, pieces: list[ArrayLike], surface_points: ArrayLike) -> int: ...
    def object_names(self) -> list[str]: ...
    def object_hulls(self, object_id: int) -> list[F64]: ...
    def describe_hand(self) -> dict[str, Any]: ...
    def task_config(self) -> dict[str, Any]: ...
    def observe(self, batch: dict[str, ArrayLike], num_threads: int | None = None) -> dict[str, Any]: ...
    def rollout(
        self,
        batch: dict[str, ArrayLike],
        record: ArrayLike | None = None,
        early_stop: bool = False,
        num_threads: int | None = None,
    ) -> dict[str, Any]: ...
