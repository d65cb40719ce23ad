"""Generated reference documents: ``docs/config.md`` from the pydantic config models,
``docs/results.md`` from the run folder's schema (``usar_swarm.base.run_files``).

The reference is written from the models themselves (type, default, bounds, description) and
the shipped profiles, so it cannot drift from the code; a unit test regenerates it and fails
when the checked-in file differs.

Examples::

    python -m usar_swarm.apps.docgen config             # rewrite docs/config.md
    python -m usar_swarm.apps.docgen config --check     # exit 1 when docs/config.md is stale
    python -m usar_swarm.apps.docgen config --out -     # print to stdout
    python -m usar_swarm.apps.docgen results            # rewrite docs/results.md
    python -m usar_swarm.apps.docgen summary-schema     # rewrite docs/summary.schema.json
"""

from __future__ import annotations

import argparse
import enum
import json
import sys
import types
import typing
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import annotated_types
from pydantic import BaseModel
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined

from usar_swarm.base import run_files
from usar_swarm.base.config.models import Config
from usar_swarm.base.config.profiles import builtin_profiles, load_profile

REPO = Path(__file__).resolve().parents[2]
CONFIG_DOC = REPO / "docs" / "config.md"
RESULTS_DOC = REPO / "docs" / "results.md"
COMMAND = "python -m usar_swarm.apps.docgen config"
RESULTS_COMMAND = "python -m usar_swarm.apps.docgen results"
SUMMARY_SCHEMA = REPO / "docs" / "summary.schema.json"
SCHEMA_COMMAND = "python -m usar_swarm.apps.docgen summary-schema"

# Unit by key suffix, longest suffix first; a key without one says its unit in its meaning.
_UNIT_SUFFIXES: tuple[tuple[str, str], ...] = (
    ("_bytes_per_s", "B/s"),
    ("timeout_per_m", "s/m"),
    ("_mps2", "m/s²"),
    ("_rps2", "rad/s²"),
    ("_mps", "m/s"),
    ("_rps", "rad/s"),
    ("_dbm", "dBm"),
    ("_db", "dB"),
    ("_deg", "deg"),
    ("_rad", "rad"),
    ("_hz", "Hz"),
    ("_kg", "kg"),
    ("_nm", "N·m"),
    ("_m2", "m²"),
    ("_m", "m"),
    ("_s", "s"),
)
_UNIT_OF_KEY: dict[str, str] = {
    "bounds": "m",
    "initial_center": "m",
    "center": "m",
    "min_xy": "m",
    "max_xy": "m",
    "poses": "m, m, rad",
    "waypoints": "m, m, rad, s",
    "hold_s_default": "s",
    "cost_scaling_factor": "1/m",
    "world_cpu_ms_per_sim_s": "ms/s",
}


def unit_of(key: str) -> str:
    """The unit a key's name carries (``duration_s`` -> ``s``), or '' when it has none."""
    if key in _UNIT_OF_KEY:
        return _UNIT_OF_KEY[key]
    for suffix, unit in _UNIT_SUFFIXES:
        if key.endswith(suffix):
            return unit
    return ""


# --------------------------------------------------------------------------- introspection


def _strip_optional(annotation: Any) -> tuple[Any, bool]:
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        optional = len(args) < len(typing.get_args(annotation))
        if len(args) == 1:
            return args[0], optional
    return annotation, False


def type_name(annotation: Any) -> str:
    """A short, reader-facing name of a field's type."""
    if annotation is type(None):
        return "null"
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return "section"
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is Annotated:  # a constrained type reads as its base type
        return type_name(args[0])
    if origin is Literal:
        return " | ".join(json.dumps(a) for a in args)
    if origin in (typing.Union, types.UnionType):
        return " | ".join(type_name(a) for a in args)
    if origin in (list, tuple, dict):
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            args = (args[0],)
        inner = ", ".join(type_name(a) for a in args)
        return f"{origin.__name__}[{inner}]"
    if isinstance(annotation, type):
        if issubclass(annotation, Path):
            return "path"
        if issubclass(annotation, enum.Enum):
            return " | ".join(json.dumps(m.value) for m in annotation)
        return annotation.__name__
    return str(annotation)


def bounds_of(info: FieldInfo) -> str:
    """The allowed range pydantic enforces: ``> 0``, ``0 ≤ x ≤ 1``, ``≥ 1 items``."""
    lower = upper = ""
    extra = []
    for meta in info.metadata:
        if isinstance(meta, annotated_types.Gt):
            lower = f"> {meta.gt}"
        elif isinstance(meta, annotated_types.Ge):
            lower = f"≥ {meta.ge}"
        elif isinstance(meta, annotated_types.Lt):
            upper = f"< {meta.lt}"
        elif isinstance(meta, annotated_types.Le):
            upper = f"≤ {meta.le}"
        elif isinstance(meta, annotated_types.MinLen):
            extra.append(f"≥ {meta.min_length} items")
        elif isinstance(meta, annotated_types.MaxLen):
            extra.append(f"≤ {meta.max_length} items")
        elif hasattr(meta, "pattern") and getattr(meta, "pattern", None):
            extra.append(f"matches `{meta.pattern}`")
    parts = [p for p in (lower, upper) if p]
    return ", ".join(parts + extra)


def default_of(info: FieldInfo) -> str:
    if info.default is PydanticUndefined and info.default_factory is None:
        return "required"
    if info.default_factory is not None:
        value = info.default_factory()  # type: ignore[call-arg]
    else:
        value = info.default
    if isinstance(value, BaseModel):
        return "see section"
    return _literal(value)


def _literal(value: Any) -> str:
    if isinstance(value, Path):
        value = str(value)
    if isinstance(value, tuple):
        value = list(value)
    text = json.dumps(value, ensure_ascii=False, default=str)
    return f"`{text}`"


def _model_of(annotation: Any) -> tuple[type[BaseModel] | None, str]:
    """The model a field holds and how: ('', a section), ('[]', a list of them), ('|', one of a
    union with a plain reference)."""
    annotation, _ = _strip_optional(annotation)
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation, ""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is list and args and isinstance(args[0], type) and issubclass(args[0], BaseModel):
        return args[0], "[]"
    if origin in (typing.Union, types.UnionType):
        for arg in args:
            if isinstance(arg, type) and issubclass(arg, BaseModel):
                return arg, "|"
    return None, ""


@dataclass(frozen=True)
class Section:
    path: str
    model: type[BaseModel]
    note: str = ""


def sections(root: type[BaseModel] = Config) -> Iterator[Section]:
    """Every model of the config tree, depth first in field order, with its dotted path."""

    def walk(path: str, model: type[BaseModel], note: str) -> Iterator[Section]:
        yield Section(path, model, note)
        for key, info in model.model_fields.items():
            inner, how = _model_of(info.annotation)
            if inner is None:
                continue
            child = f"{path}.{key}" if path else key
            if how == "[]":
                yield from walk(f"{child}[]", inner, "each item of the list")
            elif how == "|":
                yield from walk(child, inner, "the inline form (a mapping instead of a name)")
            else:
                yield from walk(child, inner, "")

    for key, info in root.model_fields.items():
        inner, _ = _model_of(info.annotation)
        if inner is not None:
            yield from walk(key, inner, "")


def undocumented_fields(root: type[BaseModel] = Config) -> list[str]:
    """Dotted keys whose field has no description (the reference would leave them blank).

    A field holding a section needs none: its own section's table describes it.
    """
    return [
        f"{s.path}.{key}"
        for s in sections(root)
        for key, info in s.model.model_fields.items()
        if not (info.description or "").strip() and _model_of(info.annotation) == (None, "")
    ]


# --------------------------------------------------------------------------- rendering


def _anchor(path: str) -> str:
    return path.replace(".", "-").replace("[]", "-item")


def _cell(text: str) -> str:
    # Outside code spans < and > would start HTML; inside them an entity shows as typed
    parts = text.replace("|", "\\|").split("`")
    for k in range(0, len(parts), 2):
        parts[k] = parts[k].replace("<", "&lt;").replace(">", "&gt;")
    return " ".join("`".join(parts).split())


def _sentences(first: str, then: str) -> str:
    first = first.strip()
    if first and first[-1] not in ".:;)":
        first += "."
    return f"{first} {then}".strip()


def _profile_values() -> dict[str, dict[str, Any]]:
    """Dotted key -> {profile: value} over the shipped profiles."""
    out: dict[str, dict[str, Any]] = {}
    for name in builtin_profiles():
        for dotted, value in load_profile(name).items():
            out.setdefault(dotted, {})[name] = value
    return out


def _doc_of(model: type[BaseModel]) -> str:
    doc = model.__doc__ or ""
    if model.__doc__ == BaseModel.__doc__ or doc.startswith("!!! abstract"):
        return ""
    return " ".join(doc.strip().split("\n\n")[0].split())


_INTRO = """\
# Configuration reference

Generated from the pydantic models in `usar_swarm/base/config/` by `{command}`; do not edit by
hand (`tests/unit/test_docs_current.py` fails when this file is not current).

A run config is one YAML file whose top-level keys are the sections below; every key is
optional and takes the default shown. Unknown keys are errors with a suggestion
(`configs/demo.yaml: robots.cuont: unknown key (did you mean 'count'?)`). Relative paths are
relative to the config file. The effective config, with every default filled in, is saved as
`config.yaml` in each run folder.

Precedence, lowest first: the defaults here, the run config file, the profile
(`usar-swarm run --profile NAME`, files in `usar_swarm/assets/profiles/`), then explicit
overrides (`--set KEY.PATH=VALUE`, `--robots`, `--seed`, …). The **profiles** column shows the
value each shipped profile sets; a blank cell means the profile leaves the key alone.

Units: a key's suffix names its unit (`_m` metres, `_s` seconds — simulated unless the meaning
says wall —, `_hz` per second, `_deg` degrees, `_rad` radians, `_mps` m/s, `_rps` rad/s,
`_mps2` m/s², `_dbm` dBm, `_db` dB); the **unit** column repeats it. `null` is YAML's empty
value (`~` or `null`).
"""


def render_config_reference() -> str:
    """The whole ``docs/config.md`` text."""
    profiles = _profile_values()
    names = builtin_profiles()
    all_sections = list(sections())
    lines = [_INTRO.format(command=COMMAND), "## Sections", ""]
    for s in all_sections:
        indent = "  " * s.path.count(".")
        lines.append(f"{indent}- [`{s.path}`](#{_anchor(s.path)})")
    lines.append("")
    for s in all_sections:
        lines += _render_section(s, profiles, names)
    return "\n".join(lines).rstrip() + "\n"


def _render_section(s: Section, profiles: dict[str, dict[str, Any]], names: list[str]) -> list[str]:
    out = [f'<a id="{_anchor(s.path)}"></a>', "", f"## `{s.path}`", ""]
    doc = _doc_of(s.model)
    if s.note:
        out += [f"*{s.note[0].upper()}{s.note[1:]}.*", ""]
    if doc:
        out += [doc, ""]
    key_prefix = s.path.replace("[]", "")
    out += [
        "| key | type | unit | default | allowed | profiles | meaning |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, info in s.model.model_fields.items():
        dotted = f"{key_prefix}.{key}"
        inner, how = _model_of(info.annotation)
        kind = type_name(info.annotation)
        default = default_of(info)
        meaning = info.description or ""
        if inner is not None:
            target = f"{s.path}.{key}" + ("[]" if how == "[]" else "")
            link = f"[`{target}`](#{_anchor(target)})"
            if how == "[]":
                kind, meaning = "list", _sentences(meaning, f"Items: see {link}.")
            elif how == "|":
                kind = kind.replace("section", "mapping")
                meaning = _sentences(meaning, f"Inline form: see {link}.")
            else:
                kind, default, meaning = "section", "", _sentences(meaning, f"See {link}.")
        set_by = profiles.get(dotted, {})
        prof = "; ".join(f"{n}: {_literal(set_by[n])}" for n in names if n in set_by)
        out.append(
            "| "
            + " | ".join(
                _cell(c)
                for c in (
                    f"`{key}`",
                    kind,
                    unit_of(key),
                    default,
                    bounds_of(info),
                    prof,
                    meaning,
                )
            )
            + " |"
        )
    out.append("")
    return out


# --------------------------------------------------------------------------- results.md

_PLACEHOLDER = {"robots": "<robot>", "pairs": "<a-b>"}
_RESULT_UNITS = {"poses": "", "stamp": "s"}


def _models_in(annotation: Any) -> tuple[list[type[BaseModel]], str]:
    """The models a result field holds and how: '' (a section, or one of a union), '[]' (a
    list of them), '{}' (a map from names to them)."""
    annotation, _ = _strip_optional(annotation)
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)

    def models(items: tuple[Any, ...]) -> list[type[BaseModel]]:
        return [a for a in items if isinstance(a, type) and issubclass(a, BaseModel)]

    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation], ""
    if origin is list:
        return models(args), "[]"
    if origin is dict and len(args) == 2:
        return models(args[1:]), "{}"
    if origin in (typing.Union, types.UnionType):
        return models(args), ""
    return [], ""


def result_sections() -> list[Section]:
    """summary.json's models, depth first, with their paths (``robots.<robot>.slam``)."""
    out: list[Section] = []

    def walk(path: str, model: type[BaseModel]) -> None:
        out.append(Section(path, model))
        for key, info in model.model_fields.items():
            inner, how = _models_in(info.annotation)
            child = f"{path}.{key}" if path else key
            if how == "[]":
                child += "[]"
            elif how == "{}":
                child += "." + _PLACEHOLDER.get(key, "<name>")
            for k, m in enumerate(inner):
                walk(child if k == 0 else f"{child} ({m.__name__})", m)

    walk("", run_files.Summary)
    return out


def _result_type(info: FieldInfo) -> str:
    inner, how = _models_in(info.annotation)
    if not inner:
        return type_name(info.annotation)
    _, optional = _strip_optional(info.annotation)
    kind = {"[]": "list", "{}": "map", "": "section"}[how]
    if len(inner) > 1:
        kind = " | ".join("section" for _ in inner)
    return kind + (" | null" if optional or info.default is None else "")


_RESULTS_INTRO = """# Result files of a run

Generated from `usar_swarm/base/run_files.py` by `{command}`; do not edit by hand
(`tests/unit/test_docs_current.py` fails when this file is not current). A run folder can be
checked against this schema with `python -m usar_swarm.base.run_files RUN_DIR` (exit code 1
and one line per difference when it does not match); `tests/integration/test_results_schema.py`
does so on real runs. `summary.json`'s JSON Schema, for validators in other languages, is
[summary.schema.json](summary.schema.json).

Times are simulated seconds unless a key says wall; units follow the key's suffix as in
[config.md](config.md) (`_m` metres, `_s` seconds, `_m2` square metres, `_hz` per second).
A folder holds the last episode's files; `summary.json`'s `episodes` has every episode.
"""


def _rows(model: type[BaseModel], path: str) -> list[str]:
    lines = ["| key | type | unit | meaning |", "|---|---|---|---|"]
    for key, info in model.model_fields.items():
        inner, how = _models_in(info.annotation)
        meaning = info.description or ""
        if inner:
            child = f"{path}.{key}" if path else key
            child += {"[]": "[]", "{}": "." + _PLACEHOLDER.get(key, "<name>"), "": ""}[how]
            links = ", ".join(
                f"[`{child if k == 0 else f'{child} ({m.__name__})'}`](#{_anchor_r(child, k, m)})"
                for k, m in enumerate(inner)
            )
            meaning = _sentences(meaning, f"See {links}.")
        unit = _RESULT_UNITS.get(key, unit_of(key))
        cells = (f"`{key}`", _result_type(info), unit, meaning)
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return lines


def _anchor_r(path: str, k: int = 0, model: type[BaseModel] | None = None) -> str:
    base = "summary" + ("-" + path if path else "")
    if k and model is not None:
        base += "-" + model.__name__
    return base.replace(".", "-").replace("[]", "-item").replace("<", "").replace(">", "")


def _table(header: tuple[str, ...], rows: Any) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(_cell(str(c)) for c in row) + " |" for row in rows]
    return out + [""]


def render_summary_schema() -> str:
    """``summary.json``'s JSON Schema, for readers in any language."""
    schema = run_files.Summary.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["$comment"] = f"generated by `{SCHEMA_COMMAND}` from usar_swarm/base/run_files.py"
    return json.dumps(schema, indent=2, ensure_ascii=False) + "\n"


def render_results_reference() -> str:
    """The whole ``docs/results.md`` text."""
    rf = run_files
    lines = [_RESULTS_INTRO.format(command=RESULTS_COMMAND), "## Files", ""]
    lines += _table(("file", "what"), ((f"`{f}`", w) for f, w in rf.RUN_FILES))
    lines += ["## `summary.json`", ""]
    for s in result_sections():
        if s.path:
            name = s.path if "(" not in s.path else s.path
            k = 1 if "(" in s.path else 0
            plain = s.path.split(" (")[0]
            lines += [f'<a id="{_anchor_r(plain, k, s.model)}"></a>', "", f"### `{name}`", ""]
        else:
            lines += [f'<a id="{_anchor_r("")}"></a>', ""]
        doc = _doc_of(s.model)
        if doc:
            lines += [doc, ""]
        lines += _rows(s.model, s.path.split(" (")[0]) + [""]
    lines += [
        "## `summary.json` of a run that lost its world server",
        "",
        _doc_of(rf.IncompleteSummary) or "",
        "",
        "The world writes `trajectories.npz` and `commands.npz` every `run.flush_interval_s`"
        " and `events.jsonl` line by line, each agent its maps when the world goes; the launcher"
        " (`usar-swarm run`, exit code 4) then writes this summary:",
        "",
    ]
    lines += _rows(rf.IncompleteSummary, "") + [""]
    lines += [f'<a id="{_anchor_r("incomplete")}"></a>', "", "### `incomplete`", ""]
    lines += _rows(rf.Incomplete, "incomplete") + [""]
    lines += [
        "## `trajectories.npz`",
        "",
        "One float64 array per robot name, one row per ground-truth sample"
        " (`run.trajectory_rate_hz`, 10 Hz), columns:",
        "",
    ]
    lines += _table(
        ("column", "name", "meaning"),
        ((k, f"`{n}`", m) for k, (n, m) in enumerate(rf.TRAJECTORY_COLUMNS)),
    )
    lines += [
        "## `commands.npz`",
        "",
        "One float64 array per robot name, one row per command the world applied, columns:",
        "",
    ]
    lines += _table(
        ("column", "name", "meaning"),
        ((k, f"`{n}`", m) for k, (n, m) in enumerate(rf.COMMAND_COLUMNS)),
    )
    lines += [
        "## `maps/<robot>_layers.npz`",
        "",
        "The robot's final grid on its own lattice (row = y index, column = x index: cell (r, c)"
        " covers x = origin[0] + c·resolution, y = origin[1] + r·resolution):",
        "",
    ]
    lines += _table(
        ("array", "dtype [shape]", "meaning"), ((f"`{a}`", t, m) for a, t, m in rf.LAYERS)
    )
    lines += [
        "## `maps/<robot>.pgm`, `maps/<robot>.yaml`",
        "",
        "ROS map_server files as `map_saver` writes them: a binary PGM (P5) with 254 free,"
        " 0 occupied, 205 unknown, first image row = largest y; the YAML has `image`,"
        " `resolution` (m), `origin` [x, y, yaw] of the lower-left pixel, `negate: 0`,"
        " `occupied_thresh: 0.65`, `free_thresh: 0.196`, `mode: trinary`.",
        "",
        "## `events.jsonl`",
        "",
        "One JSON object per line, in the order written; every record has:",
        "",
    ]
    lines += _table(("field", "meaning"), ((f"`{f}`", m) for f, m in rf.EVENT_FIELDS))
    lines += ["Event kinds and their further fields:", ""]
    lines += _table(
        ("event", "meaning and fields"), ((f"`{k}`", m) for k, m in rf.EVENT_KINDS.items())
    )
    lines += [
        "## `radio/<robot>.jsonl`",
        "",
        "The robot's radio log, one JSON object per line, `ev` one of (sim times in s, sizes in"
        " bytes):",
        "",
    ]
    lines += _table(("ev", "fields"), ((f"`{k}`", m) for k, m in rf.RADIO_RECORDS.items()))
    lines += [
        "## `world.json`",
        "",
        "The world as built: `format` (`usar-swarm-world`), `version`, `seed`, `size` [W, H] m,"
        " `wall_height_m`, `wall_thickness_m`, `walls` and `obstacles` (each with `kind` and its"
        " box `parts`: `shape`, `half_extents`, `offset`, `yaw`, m and rad), `terrain` (the"
        " heightfield, base64 little-endian float32, or null) and `info` (what generation"
        " achieved: `density_requested`, `density_achieved`, `obstacles`, …). `world.file:"
        " <run>/world.json` runs the same world again.",
        "",
        "## `logs/`",
        "",
        "`logs/world.log` and `logs/<robot>.log`: each process's stdout and stderr, as the"
        " launcher started them (a robot agent started by hand with `--run-dir` writes its maps"
        " and radio log there, its output wherever its shell sends it).",
    ]
    return "\n".join(lines).rstrip() + "\n"


# --------------------------------------------------------------------------- command


def write_or_check(text: str, *, out: Path, check: bool, command: str = COMMAND) -> int:
    """0 when ``out`` holds ``text`` (check) or was written; 1 when a check finds it stale."""
    if check:
        current = out.read_text() if out.is_file() else ""
        if current != text:
            print(f"{out} is not current: run `{command}`", file=sys.stderr)
            return 1
        return 0
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f"wrote {out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m usar_swarm.apps.docgen",
        description="Write the generated reference documents.",
        epilog=__doc__.split("Examples::", 1)[1] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="doc", required=True)
    cfg = sub.add_parser("config", help="docs/config.md from the config models")
    cfg.add_argument("--out", default=str(CONFIG_DOC), help="file to write, '-' for stdout")
    cfg.add_argument("--check", action="store_true", help="exit 1 when the file is not current")
    res = sub.add_parser("results", help="docs/results.md from usar_swarm/base/run_files.py")
    res.add_argument("--out", default=str(RESULTS_DOC), help="file to write, '-' for stdout")
    res.add_argument("--check", action="store_true", help="exit 1 when the file is not current")
    sch = sub.add_parser("summary-schema", help="docs/summary.schema.json (JSON Schema)")
    sch.add_argument("--out", default=str(SUMMARY_SCHEMA), help="file to write, '-' for stdout")
    sch.add_argument("--check", action="store_true", help="exit 1 when the file is not current")
    args = parser.parse_args(argv)
    if args.doc == "results":
        text, command = render_results_reference(), RESULTS_COMMAND
    elif args.doc == "summary-schema":
        text, command = render_summary_schema(), SCHEMA_COMMAND
    else:
        text, command = render_config_reference(), COMMAND
    if args.out == "-":
        sys.stdout.write(text)
        return 0
    return write_or_check(text, out=Path(args.out), check=args.check, command=command)


if __name__ == "__main__":
    raise SystemExit(main())
