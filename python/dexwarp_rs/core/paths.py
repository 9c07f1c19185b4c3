"""Where dexwarp finds things: the reference data, the built-in assets, the hand model and the cache.

Lookup rules (each function documents its own):

* Reference data (GraspM3 sample, official hand): ``$DEXWARP_DATA``, else ``<repo>/../shared/data`` when that
  folder exists, else none. ``<repo>`` is the source checkout: the nearest folder above this package that holds
  a ``pyproject.toml``. An installed wheel has no checkout, so there only ``$DEXWARP_DATA`` works.
* Built-in assets (the generated objects, the built-in hand, the demo, the encoder): ``$DEXWARP_ASSETS``, else
  the first ``assets/`` folder (holding ``objects/`` or ``hand/``) found searching upward from inside this
  package: the package's own ``dexwarp_rs/assets``, which wheels ship and which ``<repo>/assets`` links to in a
  checkout.
* Cache (CoACD decompositions of user meshes): ``$DEXWARP_CACHE``, else ``~/.cache/dexwarp``.

Recorded paths (hand labels, encoder and object sources in files the project writes and ships) are stored as
*references* that mean the same file on any machine (``portable`` writes them, ``resolve_ref`` reads them):

* ``assets/<rel>``: ``<rel>`` inside the built-in assets folder (``assets_dir()``);
* ``$DEXWARP_DATA/<rel>``: ``<rel>`` inside the reference-data folder (``data_dir()``);
* any other relative path: relative to the source checkout (``repo_root()``), else to the working directory;
* an absolute path: that file (a user's file outside all three; such files are not portable).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

DATA_ENV = "DEXWARP_DATA"
ASSETS_ENV = "DEXWARP_ASSETS"
CACHE_ENV = "DEXWARP_CACHE"

_PACKAGE_DIR = Path(__file__).resolve().parents[1]  # the dexwarp_rs folder (this module is in dexwarp_rs/core)

# Relative locations inside the data folder (its README.md) and the assets folder.
OFFICIAL_HAND_RELPATH = Path("linkerhand_o6/right/linkerhand_o6_right6d.urdf")
BUILTIN_HAND_RELPATH = Path("hand/o6_builtin.urdf")
BUILTIN_ENCODER_RELPATH = Path("encoder/pointnet_encoder.pt")


def _env_dir(var: str) -> Path | None:
    """The folder named by environment variable ``var``; an error if it is set but is not a folder."""
    value = os.environ.get(var)
    if not value:
        return None
    path = Path(value).expanduser()
    if not path.is_dir():
        raise FileNotFoundError(f"${var} = {value!r} is not a folder")
    return path.resolve()


def repo_root() -> Path | None:
    """The source checkout holding this package (the nearest folder above it with a ``pyproject.toml``), or
    None for an installed package."""
    for folder in _PACKAGE_DIR.parents:
        if (folder / "pyproject.toml").is_file():
            return folder
    return None


def data_dir() -> Path | None:
    """The reference-data folder: ``$DEXWARP_DATA``, else ``<repo>/../shared/data`` if it exists, else None.

    Raises FileNotFoundError when ``$DEXWARP_DATA`` is set but is not a folder (a typo should not silently
    turn into "no data")."""
    explicit = _env_dir(DATA_ENV)
    if explicit is not None:
        return explicit
    root = repo_root()
    if root is not None:
        candidate = root.parent / "shared" / "data"
        if candidate.is_dir():
            return candidate.resolve()
    return None


def graspm3_dir() -> Path | None:
    """``<data>/graspm3`` (trajectories, meshdata, Isaac labels) when the data folder has it, else None."""
    data = data_dir()
    if data is None or not (data / "graspm3").is_dir():
        return None
    return data / "graspm3"


# An ``assets/`` folder is dexwarp's when it holds one of these (so an unrelated ``assets/`` higher up, e.g.
# beside a virtual environment, is not taken for it).
_ASSET_MARKERS = ("objects", "hand")


def assets_dir() -> Path:
    """The built-in assets folder: ``$DEXWARP_ASSETS``, else the first ``assets/`` holding ``objects/`` or
    ``hand/`` found searching upward from inside this package (the package's own ``assets/``, shipped in
    wheels). Raises FileNotFoundError naming every place looked at."""
    explicit = _env_dir(ASSETS_ENV)
    if explicit is not None:
        return explicit
    looked = []
    for folder in (_PACKAGE_DIR, *_PACKAGE_DIR.parents):
        candidate = folder / "assets"
        looked.append(str(candidate))
        if any((candidate / marker).is_dir() for marker in _ASSET_MARKERS):
            return candidate
    raise FileNotFoundError(
        "dexwarp's built-in assets folder was not found: no 'assets/' with objects/ or hand/ in "
        + ", ".join(looked)
        + f". The package is incomplete; reinstall it or set ${ASSETS_ENV} to a checkout's assets/ folder."
    )


def official_hand_urdf() -> Path | None:
    """The challenge's hand, ``<data>/linkerhand_o6/right/linkerhand_o6_right6d.urdf``, when present."""
    data = data_dir()
    if data is None:
        return None
    path = data / OFFICIAL_HAND_RELPATH
    return path if path.is_file() else None


def builtin_hand_urdf() -> Path:
    """The project's own O6 model, ``assets/hand/o6_builtin.urdf`` (it may not exist; see resolve_hand)."""
    return assets_dir() / BUILTIN_HAND_RELPATH


def builtin_encoder() -> Path:
    """The encoder weights the project trained and ships, ``assets/encoder/pointnet_encoder.pt``."""
    return assets_dir() / BUILTIN_ENCODER_RELPATH


# The prefixes of a reference (see the module docstring).
ASSETS_REF = "assets"
DATA_REF = "$" + DATA_ENV


def is_data_ref(text: str) -> bool:
    """Whether ``text`` is a ``$DEXWARP_DATA/...`` reference (or the data folder itself)."""
    return text == DATA_REF or text.startswith(DATA_REF + "/")


def _relative_to(path: Path, folder: Path | None) -> str | None:
    if folder is None:
        return None
    try:
        return path.relative_to(folder.resolve()).as_posix()
    except ValueError:
        return None


def _quiet(folder: Callable[[], Path | None]) -> Path | None:
    """``folder()``, or None where it raises FileNotFoundError (a missing folder cannot hold the path)."""
    try:
        return folder()
    except FileNotFoundError:
        return None


def portable(path: str | os.PathLike[str]) -> str:
    """``path`` (a file on this machine, relative to the working directory unless absolute) as a reference
    that means the same file on another machine: ``assets/<rel>`` inside the built-in assets,
    ``$DEXWARP_DATA/<rel>`` inside the data folder, ``<rel>`` inside the checkout, else the absolute path.
    A ``$DEXWARP_DATA/...`` reference is returned unchanged."""
    text = os.fspath(path)
    if is_data_ref(text):
        return text
    resolved = Path(text).expanduser().resolve()
    for folder, prefix in ((_quiet(assets_dir), ASSETS_REF), (_quiet(data_dir), DATA_REF), (repo_root(), "")):
        rel = _relative_to(resolved, folder)
        if rel is not None:
            return rel if not prefix else prefix if rel == "." else f"{prefix}/{rel}"
    return str(resolved)


def data_ref(path: str) -> str:
    """``path`` as a ``$DEXWARP_DATA/<rel>`` reference when it lies inside the reference-data folder (relative
    paths taken from the working directory, as typed), else unchanged; "" stays "". What recorded configs hold
    for their file fields (``RunConfig.recorded``): a run on the shared data names it the same way on every
    machine, while a user's own paths keep the meaning they were typed with."""
    if not path:
        return path
    ref = portable(path)
    return ref if is_data_ref(ref) else path


def resolve_data_ref(text: str) -> str:
    """A ``$DEXWARP_DATA/<rel>`` reference as the path on this machine; any other text unchanged, and the
    reference unchanged where there is no data folder (the reader's "does not exist" error then names it)."""
    if not is_data_ref(text):
        return text
    here = resolve_ref(text)
    return text if here is None else str(here)


def portable_label(label: str) -> str:
    """A label of the form ``"what (/absolute/path)"`` (hand labels, object-set sources) with its path made
    ``portable``; any other label unchanged."""
    if not (label.endswith(")") and "(" in label):
        return label
    head, inner = label[: label.rindex("(")], label[label.rindex("(") + 1 : -1]
    return f"{head}({portable(inner)})" if Path(inner).is_absolute() else label


def resolve_ref(ref: str | os.PathLike[str]) -> Path | None:
    """The file a reference of ``portable`` names on this machine; None for a ``$DEXWARP_DATA/...`` reference
    where there is no data folder. Whether the file exists is the caller's business."""
    text = os.fspath(ref)
    if is_data_ref(text):
        data = data_dir()
        return None if data is None else data / text[len(DATA_REF) + 1 :]
    path = Path(text).expanduser()
    if path.is_absolute():
        return path
    if path.parts and path.parts[0] == ASSETS_REF:
        assets = _quiet(assets_dir)
        if assets is not None:
            return assets.joinpath(*path.parts[1:])
    root = repo_root()
    return root / path if root is not None else path


def locate_encoder(recorded: str | os.PathLike[str]) -> Path:
    """The encoder weights a checkpoint recorded (a reference of ``portable`` or an absolute path): that file
    when it exists, else the built-in encoder (a run trained in a checkout or wheel elsewhere). The caller
    checks the weights' identity against the checkpoint's, so a wrong guess is an error there, never a silent
    mismatch."""
    path = resolve_ref(recorded)
    return path if path is not None and path.is_file() else builtin_encoder()


def resolve_hand(path: str | os.PathLike[str] | None = None) -> tuple[Path, str]:
    """The hand URDF to simulate and a label saying which one it is.

    ``path`` given → that file ("user URDF (...)"); else the official URDF from the data folder ("official
    URDF (...)"); else the built-in model ("built-in hand (...)"). The label names the file by its ``portable``
    reference ("built-in hand (assets/hand/o6_builtin.urdf)"), since labels are written into demos, reports
    and checkpoints that other machines read. Raises FileNotFoundError when the chosen or every candidate
    file is missing, naming what was looked for."""
    if path is not None:
        user = Path(path).expanduser()
        if not user.is_file():
            raise FileNotFoundError(f"hand URDF {str(user)!r} does not exist")
        user = user.resolve()
        for known, label in ((official_hand_urdf(), "official URDF"), (_builtin_or_none(), "built-in hand")):
            if known is not None and known.resolve() == user:
                return user, f"{label} ({portable(user)})"
        return user, f"user URDF ({portable(user)})"
    official = official_hand_urdf()
    if official is not None:
        return official, f"official URDF ({portable(official)})"
    looked = [f"${DATA_ENV}/{OFFICIAL_HAND_RELPATH}"]
    try:
        builtin = builtin_hand_urdf()
    except FileNotFoundError as exc:
        looked.append(f"assets/{BUILTIN_HAND_RELPATH} ({exc})")
    else:
        if builtin.is_file():
            return builtin, f"built-in hand ({portable(builtin)})"
        looked.append(str(builtin))
    raise FileNotFoundError("no hand URDF found; looked for " + ", ".join(looked) + "; pass one explicitly")


def locate_hand(label: str) -> str | None:
    """The hand URDF a label of ``resolve_hand`` names, on this machine. The built-in and the official hand
    are this machine's (whatever path the label recorded: an absolute path from another checkout must not
    pull in that checkout's files); a user URDF is the file its reference names when it exists, else None."""
    label = label or ""
    if label.startswith("built-in hand"):
        here = _builtin_or_none()
    elif label.startswith("official URDF"):
        here = official_hand_urdf()
    else:
        ref = label[label.rindex("(") + 1 : -1] if label.endswith(")") and "(" in label else label
        here = resolve_ref(ref) if ref else None
        here = here if here is not None and here.is_file() else None
    return str(here) if here is not None else None


def _builtin_or_none() -> Path | None:
    try:
        path = builtin_hand_urdf()
    except FileNotFoundError:
        return None
    return path if path.is_file() else None


def cache_dir() -> Path:
    """Where derived files are cached: ``$DEXWARP_CACHE``, else ``~/.cache/dexwarp``. Not created here."""
    value = os.environ.get(CACHE_ENV)
    if value:
        return Path(value).expanduser()
    return Path.home() / ".cache" / "dexwarp"
