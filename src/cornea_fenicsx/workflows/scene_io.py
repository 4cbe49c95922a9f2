"""Scene files: read a TOML file, apply `--set` overrides, resolve relative paths, validate it
into a `Scene`; and write a Scene back as TOML (every key explicit, so a run's scene.toml
reproduces it)."""

from __future__ import annotations

import tomllib
from pathlib import Path

from ..errors import InputError
from .reference import resolve_paths
from .scene import Scene
from .schema import build


def parse_override(text: str) -> tuple[list[str], object]:
    """'section.key=value' -> (['section', 'key'], value); value parsed as TOML, else a string."""
    if "=" not in text:
        raise InputError("--set", f"expects section.key=value (got {text!r})")
    path, raw = text.split("=", 1)
    keys = path.strip().split(".")
    if not all(keys):
        raise InputError("--set", f"expects section.key=value (got {text!r})")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return keys, value


def apply_overrides(table: dict, overrides: list[str]) -> dict:
    for text in overrides:
        keys, value = parse_override(text)
        node = table
        for k in keys[:-1]:
            node = node.setdefault(k, {})
            if not isinstance(node, dict):
                raise InputError(".".join(keys), "overrides a value that is not a table")
        node[keys[-1]] = value
    return table


def read_table(path: Path) -> dict:
    """The scene file's TOML table. A file with no table or key (empty, or only comments and
    blank lines) is refused: it is far more likely a truncated or wrong file than a request
    for the default scene, and `--set` overrides do not make it one (write `[loading]` for
    the defaults)."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            table = tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(str(path), "no such scene file") from None
    except tomllib.TOMLDecodeError as err:
        raise InputError(str(path), f"is not valid TOML ({err})") from None
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(str(path), f"cannot be read ({err})") from None
    if not table:
        raise InputError(str(path), "the scene file is empty (no table or key); give at least one "
                         "section, e.g. [loading]")
    return table


def load_scene(path: Path, overrides: list[str] = ()) -> Scene:
    """Read, override and validate a scene file. Relative file paths (reference.PATH_KEYS) are
    relative to the scene file's directory, those given by --set to the current directory."""
    table = resolve_paths(read_table(path), Path(path).absolute().parent)
    table = resolve_paths(apply_overrides(table, list(overrides)), Path.cwd())
    _check_resolution_keys(table.get("mesh"))
    return build(Scene, table)


def _check_resolution_keys(mesh) -> None:
    """With resolution = 'auto' the mesh size is chosen, so giving it as well is a contradiction."""
    if isinstance(mesh, dict) and mesh.get("resolution") == "auto":
        for key in ("n_meridian", "n_layers"):
            if key in mesh:
                raise InputError(f"mesh.{key}", "must not be given with mesh.resolution = 'auto' "
                                 "(the resolution chooses it); remove it or set resolution = 'manual'")


def scene_to_toml(scene: Scene) -> str:
    """The scene as TOML (every key explicit), for reproducing a run from its output alone."""
    lines: list[str] = []

    def fmt(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        if isinstance(v, float):
            return repr(v)
        return str(v)

    def emit(table, path):
        # None (an Optional key left unset) has no TOML form: omitted, it reads back as None
        table = {k: v for k, v in table.items() if v is not None}
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict) or k == "petsc_options"}
        subs = {k: v for k, v in table.items() if k not in scalars}
        if path:
            lines.append(f"\n[{'.'.join(path)}]")
        for k, v in scalars.items():
            if isinstance(v, dict):
                inner = ", ".join(f'"{kk}" = {fmt(vv)}' for kk, vv in v.items())
                lines.append(f"{k} = {{{inner}}}")
            else:
                lines.append(f"{k} = {fmt(v)}")
        for k, v in subs.items():
            emit(v, path + [k])

    table = scene.to_dict()
    if scene.mesh.resolution == "auto":  # chosen, not given (load_scene refuses both)
        for key in ("n_meridian", "n_layers"):
            table["mesh"].pop(key)
    emit(table, [])
    return "\n".join(lines).lstrip() + "\n"
