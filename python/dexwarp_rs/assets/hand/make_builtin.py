#!/usr/bin/env python3
"""Generate dexwarp's built-in LinkerHand O6 description, ``assets/hand/o6_builtin.urdf``.

What is copied and what is ours:

* Copied as facts from the official ``linkerhand_o6_right6d.urdf`` (read from ``$DEXWARP_DATA``, default
  ``<repo>/../shared/data``): the link and joint names, the joint origins, axes and limits, the ``<mimic>``
  couplings, and the link inertials. Visual elements and materials are left out.
* The project's own collision geometry:
  - each finger link: a convex hull of at most ``--budget`` (32) vertices fitted to the official link
    mesh's convex hull: greedy farthest-outside-vertex insertion (the same method as the Rust
    ``mesh::ConvexHull::simplified``; qhull here, parry there), which only loses volume, then a uniform
    outward offset along the vertex normals chosen to maximise the volume IoU with the full hull; written
    as ``meshes/<link>.obj``;
  - the palm: the inertia-equivalent box of the official base-link inertial, centred at its COM (the palm
    mesh is not public; the Rust ``hand::palm_approximation`` builds the same box).

Run from anywhere with the project venv: ``python assets/hand/make_builtin.py``. It prints, per link, how
closely the built-in hull fits the official mesh hull (Hausdorff distance, volume IoU, bounding box).
"""

from __future__ import annotations

import argparse
import os
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, HalfspaceIntersection

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[3]  # assets/hand -> assets -> dexwarp_rs -> python -> the checkout
OFFICIAL_URDF = "linkerhand_o6/right/linkerhand_o6_right6d.urdf"
PALM_LINK = "rh_hand_base_link"
# Vertex budget of a built-in finger hull (the brief: "a convex hull of <= 32 vertices per finger link").
DEFAULT_BUDGET = 32
# OBJ coordinates are written in metres with this many decimals (0.1 um).
OBJ_DECIMALS = 7


def data_root() -> Path:
    return Path(os.environ.get("DEXWARP_DATA", REPO.parent / "shared" / "data"))


def initial_simplex(p: np.ndarray) -> list[int]:
    """Quickhull's initial tetrahedron: lowest x, farthest from it, farthest from that line, from that plane."""
    i0 = int(np.argmin(p[:, 0]))
    i1 = int(np.argmax(np.linalg.norm(p - p[i0], axis=1)))
    d = (p[i1] - p[i0]) / np.linalg.norm(p[i1] - p[i0])
    v = p - p[i0]
    i2 = int(np.argmax(np.linalg.norm(v - np.outer(v @ d, d), axis=1)))
    n = np.cross(p[i1] - p[i0], p[i2] - p[i0])
    i3 = int(np.argmax(np.abs(v @ n)))
    return [i0, i1, i2, i3]


def simplify_hull(vertices: np.ndarray, budget: int) -> np.ndarray:
    """At most ``budget`` hull vertices: greedily add the vertex farthest outside the current sub-hull."""
    if len(vertices) <= budget:
        return vertices
    tol = 1e-5 * np.linalg.norm(vertices.max(0) - vertices.min(0))
    chosen = initial_simplex(vertices)
    while len(chosen) < budget:
        sub = ConvexHull(vertices[chosen])
        # qhull equations: n.x + d <= 0 inside, n outward unit.
        outside = (vertices @ sub.equations[:, :3].T + sub.equations[:, 3]).max(axis=1)
        outside[chosen] = -np.inf
        best = int(np.argmax(outside))
        if outside[best] <= tol:
            break
        chosen.append(best)
    sub = ConvexHull(vertices[chosen])
    return vertices[chosen][sub.vertices]


def intersection_volume(a: np.ndarray, b: np.ndarray) -> float:
    """Volume of the intersection of the convex hulls of two point sets (both contain a's vertex mean)."""
    halfspaces = np.vstack([ConvexHull(a).equations, ConvexHull(b).equations])
    corners = HalfspaceIntersection(halfspaces, a.mean(axis=0)).intersections
    return ConvexHull(corners).volume


def volume_iou(a: np.ndarray, b: np.ndarray) -> float:
    inter = intersection_volume(a, b)
    return inter / (ConvexHull(a).volume + ConvexHull(b).volume - inter)


def fit_hull(full: np.ndarray, budget: int) -> tuple[np.ndarray, float]:
    """The built-in collider of a link: the simplified hull (inscribed: it only loses volume), then pushed
    out along its vertex normals by the offset (0 to 1 mm, 0.05 mm steps) that maximises the volume IoU
    with the full hull. Returns the points and the offset."""
    sub = hull_mesh(simplify_hull(full, budget))
    best = (-1.0, 0.0, sub.vertices)
    for offset in np.arange(0.0, 1.0e-3 + 1e-12, 0.05e-3):
        moved = sub.vertices + offset * sub.vertex_normals
        moved = moved[ConvexHull(moved).vertices]
        iou = volume_iou(full, moved)
        if iou > best[0]:
            best = (iou, offset, moved)
    return best[2], best[1]


def hull_mesh(points: np.ndarray) -> trimesh.Trimesh:
    h = ConvexHull(points)
    mesh = trimesh.Trimesh(points[h.vertices], np.searchsorted(h.vertices, h.simplices), process=False)
    trimesh.repair.fix_normals(mesh)
    return mesh


def fit_report(full: np.ndarray, fitted: np.ndarray) -> dict[str, float]:
    """How the fitted hull compares with the full hull: symmetric Hausdorff distance (exact for convex
    polytopes: attained at a vertex of one of them), volume IoU, largest bounding-box face difference."""
    full_mesh, fit_mesh = hull_mesh(full), hull_mesh(fitted)

    def one_sided(points: np.ndarray, mesh: trimesh.Trimesh) -> float:
        eq = ConvexHull(mesh.vertices).equations
        inside = (points @ eq[:, :3].T + eq[:, 3]).max(axis=1) <= 0.0
        tris = mesh.triangles  # (F, 3, 3); every point against every triangle
        pairs = trimesh.triangles.closest_point(
            np.repeat(tris[None], len(points), 0).reshape(-1, 3, 3), np.repeat(points, len(tris), 0)
        )
        dist = np.linalg.norm(pairs - np.repeat(points, len(tris), 0), axis=1).reshape(len(points), -1).min(1)
        return float(np.where(inside, 0.0, dist).max())

    hausdorff = max(one_sided(full_mesh.vertices, fit_mesh), one_sided(fit_mesh.vertices, full_mesh))
    iou = volume_iou(full, fitted)
    bbox = float(np.abs(np.concatenate([full.min(0) - fitted.min(0), full.max(0) - fitted.max(0)])).max())
    return {
        "hull_vertices": len(full),
        "fit_vertices": len(fitted),
        "hausdorff_mm": 1e3 * hausdorff,
        "volume_iou": iou,
        "bbox_mm": 1e3 * bbox,
    }


def inertia_equivalent_box(mass: float, diag: np.ndarray) -> np.ndarray:
    """Full sizes of the uniform box with this mass and these principal moments: a^2 = 6(Iy + Iz - Ix)/m."""
    ix, iy, iz = diag
    return np.sqrt(6.0 / mass * np.array([iy + iz - ix, iz + ix - iy, ix + iy - iz]))


def _find(el: ET.Element, path: str) -> ET.Element:
    """The URDF element's child at ``path``; a clear error where the official URDF lacks it."""
    found = el.find(path)
    if found is None:
        raise ValueError(f"URDF: <{el.tag} name={el.get('name')!r}> has no <{path}>")
    return found


def _get(el: ET.Element, key: str) -> str:
    """The URDF element's attribute ``key``; a clear error where it is missing."""
    value = el.get(key)
    if value is None:
        raise ValueError(f"URDF: <{el.tag} name={el.get('name')!r}> has no attribute {key!r}")
    return value


def fmt(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def write_obj(path: Path, points: np.ndarray, source: str) -> None:
    mesh = hull_mesh(points)
    lines = [
        f"# dexwarp built-in collider: {len(mesh.vertices)}-vertex convex hull fitted to {source}",
        "# generated by assets/hand/make_builtin.py; metres, link frame",
    ]
    lines += [f"v {v[0]:.{OBJ_DECIMALS}f} {v[1]:.{OBJ_DECIMALS}f} {v[2]:.{OBJ_DECIMALS}f}" for v in mesh.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
    path.write_text("\n".join(lines) + "\n")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--urdf", type=Path, default=data_root() / OFFICIAL_URDF, help="the official O6 URDF")
    ap.add_argument("--out", type=Path, default=HERE, help="output folder (default: this folder)")
    ap.add_argument("--budget", type=int, default=DEFAULT_BUDGET, help="vertex budget of a finger hull")
    args = ap.parse_args()
    if not args.urdf.exists():
        sys.exit(f"{args.urdf}: the official URDF is needed to generate the built-in hand (set DEXWARP_DATA)")
    robot = ET.parse(args.urdf).getroot()
    (args.out / "meshes").mkdir(parents=True, exist_ok=True)

    out = [
        '<?xml version="1.0"?>',
        "<!-- dexwarp built-in LinkerHand O6 (right hand, 6 virtual wrist joints), generated by",
        "     assets/hand/make_builtin.py. Kinematics, joint limits, mimic couplings and inertials are the",
        "     official linkerhand_o6_right6d.urdf's (copied as facts). Collision geometry is dexwarp's own:",
        f"     convex hulls of <= {args.budget} vertices fitted to the official finger mesh hulls (meshes/*.obj),",
        "     and for the palm, whose mesh is not public, an APPROXIMATION: the box with the base link's",
        "     mass and inertia diagonal, centred at its centre of mass (hand::palm_approximation). -->",
        '<robot name="dexwarp_o6_builtin">',
    ]
    print(f"{'link':<28} {'hull':>5} {'fit':>4} {'offset mm':>9} {'Hausdorff mm':>12} {'vol IoU':>8} {'bbox mm':>8}")
    for link in robot.findall("link"):
        name = _get(link, "name")
        out.append(f'  <link name="{name}">')
        inertial = _find(link, "inertial")
        origin = inertial.find("origin")
        xyz = origin.get("xyz", "0 0 0") if origin is not None else "0 0 0"
        rpy = origin.get("rpy", "0 0 0") if origin is not None else "0 0 0"
        mass = float(_get(_find(inertial, "mass"), "value"))
        inertia = _find(inertial, "inertia")
        keys = ["ixx", "ixy", "ixz", "iyy", "iyz", "izz"]
        out.append("    <inertial>")
        out.append(f'      <origin xyz="{fmt(map(float, xyz.split()))}" rpy="{fmt(map(float, rpy.split()))}"/>')
        out.append(f'      <mass value="{mass!r}"/>')
        out.append("      <inertia " + " ".join(f'{k}="{float(_get(inertia, k))!r}"' for k in keys) + "/>")
        out.append("    </inertial>")
        collision = link.find("collision")
        if name == PALM_LINK:
            com = np.array([float(v) for v in xyz.split()])
            diag = np.array([float(_get(inertia, k)) for k in ("ixx", "iyy", "izz")])
            size = inertia_equivalent_box(mass, diag)
            out.append("    <!-- APPROXIMATION of the missing palm mesh: inertia-equivalent box at the COM -->")
            out.append("    <collision>")
            out.append(f'      <origin xyz="{fmt(com)}" rpy="0 0 0"/>')
            out.append(f'      <geometry><box size="{fmt(size)}"/></geometry>')
            out.append("    </collision>")
            print(f"{name:<28} palm box {size[0] * 100:.2f} x {size[1] * 100:.2f} x {size[2] * 100:.2f} cm at the COM")
        elif collision is not None:
            mesh_file = _get(_find(collision, "geometry/mesh"), "filename")
            corigin = collision.find("origin")
            if corigin is not None and any(
                float(v) != 0 for v in (corigin.get("xyz", "0 0 0") + " " + corigin.get("rpy", "0 0 0")).split()
            ):
                sys.exit(f"{args.urdf}: link {name}: a non-identity collision origin is not handled by this script")
            points = np.asarray(trimesh.load_mesh(args.urdf.parent / mesh_file).vertices)
            full = points[ConvexHull(points).vertices]
            fitted, offset = fit_hull(full, args.budget)
            obj = f"meshes/{name.removeprefix('rh_')}.obj"
            write_obj(args.out / obj, fitted, Path(mesh_file).name)
            # Report against what was written (rounded coordinates).
            written = np.asarray(trimesh.load_mesh(args.out / obj).vertices)
            r = fit_report(full, np.asarray(written))
            print(
                f"{name:<28} {r['hull_vertices']:>5} {r['fit_vertices']:>4} {1e3 * offset:>9.2f} "
                f"{r['hausdorff_mm']:>12.3f} {r['volume_iou']:>8.3f} {r['bbox_mm']:>8.3f}"
            )
            out.append("    <collision>")
            out.append(f'      <geometry><mesh filename="{obj}"/></geometry>')
            out.append("    </collision>")
        out.append("  </link>")
    for joint in robot.findall("joint"):
        out.append(f'  <joint name="{joint.get("name")}" type="{joint.get("type")}">')
        origin = joint.find("origin")
        if origin is not None:
            jxyz = [float(v) for v in origin.get("xyz", "0 0 0").split()]
            jrpy = [float(v) for v in origin.get("rpy", "0 0 0").split()]
            out.append(f'    <origin xyz="{fmt(jxyz)}" rpy="{fmt(jrpy)}"/>')
        out.append(f'    <parent link="{_get(_find(joint, "parent"), "link")}"/>')
        out.append(f'    <child link="{_get(_find(joint, "child"), "link")}"/>')
        out.append(f'    <axis xyz="{fmt(float(v) for v in _get(_find(joint, "axis"), "xyz").split())}"/>')
        limit = _find(joint, "limit")
        # effort and velocity are kept for URDF validity; the challenge's drives ignore them (task-spec §3.3).
        out.append(
            f'    <limit lower="{float(_get(limit, "lower"))!r}" upper="{float(_get(limit, "upper"))!r}" '
            f'effort="{float(_get(limit, "effort"))!r}" velocity="{float(_get(limit, "velocity"))!r}"/>'
        )
        mimic = joint.find("mimic")
        if mimic is not None:
            out.append(
                f'    <mimic joint="{mimic.get("joint")}" multiplier="{float(mimic.get("multiplier", 1))!r}" '
                f'offset="{float(mimic.get("offset", 0))!r}"/>'
            )
        out.append("  </joint>")
    out.append("</robot>")
    (args.out / "o6_builtin.urdf").write_text("\n".join(out) + "\n")
    print(f"wrote {args.out / 'o6_builtin.urdf'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
