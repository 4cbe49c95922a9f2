"""The restart file of a run (DIR/restart.npz): what `cornea run --restart DIR` resumes from."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from .files import write_npz


@dataclass
class RestartState:
    """What `cornea run --restart DIR` resumes from (DIR/restart.npz)."""

    scene_toml: str
    steps: list
    displacements: list
    iop_mmHg: float
    increment: float
    extra: dict = field(default_factory=dict)  # a solver's own state (arc length: workflows/path.py)


_KEYS = ("scene_toml", "steps_json", "displacements", "iop_mmHg", "increment")


def write_restart(path: Path, scene_toml: str, steps, displacements, iop_mmHg, increment, **extra) -> None:
    """DIR/restart.npz after a converged level: the scene as run, the steps and displacements so
    far, the IOP reached and the sub-step size to go on with. Not compressed: it is rewritten
    at every level. `extra`: arrays of a solver's own state, returned as RestartState.extra."""
    write_npz(path, compress=False, scene_toml=np.array(scene_toml), steps_json=np.array(json.dumps(steps)),
              displacements=np.array(displacements), iop_mmHg=np.array(iop_mmHg),
              increment=np.array(increment), **extra)


def load_restart(directory: Path) -> RestartState:
    """DIR/restart.npz, or InputError naming --restart."""
    path = Path(directory) / "restart.npz"
    try:
        data = np.load(path)
        state = RestartState(str(data["scene_toml"]), json.loads(str(data["steps_json"])),
                             list(data["displacements"]), float(data["iop_mmHg"]), float(data["increment"]),
                             {k: data[k] for k in data.files if k not in _KEYS})
    except (OSError, KeyError, ValueError) as err:
        raise InputError("--restart", f"no usable restart file {path} ({err})") from None
    return state
