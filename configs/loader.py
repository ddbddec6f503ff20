"""Reading any configuration: a YAML file (or a dict) plus `key.path=value` overrides,
validated into a StrictModel, every problem one line (`ConfigError`; exit 2 on the command line).

Overrides are parsed as YAML, so `--set ankle.end_stops.enabled=false` gives a bool. Relative
paths inside a file resolve against its directory; those given with `--set`, against the
working directory.
"""

from __future__ import annotations

import copy
import typing
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError

from configs import find_config
from configs.schema import ConfigError, safe_load_yaml, short_repr
from configs.untrusted import MAX_YAML_BYTES, read_text

__all__ = ["ConfigError", "dump_config", "format_validation_error", "load_model", "parse_override"]


def _section_model(annotation: Any) -> type[BaseModel] | None:
    """The model a field's annotation holds: itself, or the model inside an optional
    (`Section | None`) or a list of sections."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        found = _section_model(arg)
        if found is not None:
            return found
    return None


def _allowed_keys(model: type[BaseModel], loc: tuple) -> list[str]:
    """The field names allowed at the level where an unknown key `loc[-1]` appeared (a list
    index in `loc` stays at the list's section)."""
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        field = model.model_fields.get(str(part))
        section = _section_model(getattr(field, "annotation", None))
        if section is None:
            return []
        model = section
    return sorted(model.model_fields)


_BOUND_ERRORS = ("greater_than", "greater_than_equal", "less_than", "less_than_equal")


def _field_at(model: type[BaseModel], loc: tuple) -> Any:
    """The FieldInfo at a validation error's location (list indices stay at the list's
    section), or None."""
    field = None
    for part in loc:
        if isinstance(part, int):
            continue
        if model is None or str(part) not in model.model_fields:
            return None
        field = model.model_fields[str(part)]
        model = _section_model(field.annotation)
    return field


def allowed_range(model: type[BaseModel], loc: tuple) -> str | None:
    """A bounded field's whole range as `low < x <= high` (both bounds, not only the one the
    value crossed), so that an error line says what is allowed."""
    field = _field_at(model, loc)
    if field is None:
        return None
    low = high = ""
    for bound in field.metadata:
        for attr, text in (("gt", "{} <"), ("ge", "{} <="), ("lt", "< {}"), ("le", "<= {}")):
            value = getattr(bound, attr, None)
            if value is not None:
                if attr in ("gt", "ge"):
                    low = text.format(f"{value:g}") + " "
                else:
                    high = " " + text.format(f"{value:g}")
    return f"allowed: {low}{loc[-1]}{high}" if low or high else None


def format_validation_error(err: ValidationError, model: type[BaseModel], source: str) -> str:
    """One line: where, which key, which value (bounded), what is allowed."""
    first = err.errors()[0]
    loc = tuple(first["loc"])
    key = ".".join(str(p) for p in loc) or "(root)"
    if first["type"] == "extra_forbidden":
        allowed = ", ".join(_allowed_keys(model, loc))
        return f"{source}: unknown key '{key}'; allowed here: {allowed}"
    value = first.get("input")
    msg = first["msg"].removeprefix("Value error, ")
    if not loc:  # a check across fields: its message names them
        return f"{source}: {msg}"
    if first["type"] == "value_error" and isinstance(value, dict):  # a section's own check
        return f"{source}: {msg}" if msg.startswith(str(loc[0])) else f"{source}: {key}.{msg}"
    more = f" (and {len(err.errors()) - 1} more)" if len(err.errors()) > 1 else ""
    allowed = allowed_range(model, loc) if first["type"] in _BOUND_ERRORS else None
    if allowed:
        msg = f"{msg}; {allowed}"
    return f"{source}: {key}={short_repr(value)}: {msg}{more}"


def _annotation_at(model: type[BaseModel], dotted: str) -> Any:
    """The annotation of the field at a dotted key path (None if there is no such field)."""
    annotation: Any = model
    for part in dotted.split("."):
        fields = getattr(annotation, "model_fields", None)
        if not isinstance(annotation, type) or fields is None or part not in fields:
            return None
        annotation = fields[part].annotation
    return annotation


def _set_path(tree: dict, dotted: str, value: Any) -> None:
    parts = dotted.split(".")
    node = tree
    for part in parts[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"--set {dotted}: '{part}' is a value, not a section")
        node = child
    node[parts[-1]] = value


def parse_override(text: str) -> tuple[str, Any]:
    """`a.b.c=value` into ('a.b.c', parsed value)."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"--set {short_repr(text)}: expected key.path=value")
    value = safe_load_yaml(raw, f"--set {key.strip()}") if raw.strip() else None
    return key.strip(), value


def load_tree(path: Path) -> dict:
    """The mapping in a YAML file, read safely (see `configs.schema.safe_load_yaml`)."""
    tree = safe_load_yaml(read_text(path, str(path), MAX_YAML_BYTES), str(path))
    if tree is None:  # an empty file is a mistake, not "all defaults" (write {} for that)
        raise ConfigError(f"{path}: empty file; a configuration needs its sections ({{}}: all defaults)")
    if not isinstance(tree, dict):
        raise ConfigError(f"{path}: the top level must be a mapping of sections")
    return tree


def _is_path_field(model: type[BaseModel], dotted: str) -> bool:
    return "Path" in str(_annotation_at(model, dotted))


def load_model(
    source: Path | str | dict | None, overrides: list[str] | None, model: type[BaseModel],
    option: str = "--config", override_option: str = "--set",
) -> Any:
    """`model` validated from a YAML file (found as `configs.find_config` says), a dict (as a
    Python caller gives it) or the defaults (None), plus `--set` overrides."""
    found = find_config(source, option=option) if isinstance(source, str | Path) else None
    if isinstance(source, dict):
        tree = copy.deepcopy(source)
    else:
        tree = load_tree(found) if found is not None else {}
    for text in overrides or []:
        key, value = parse_override(text)
        if isinstance(value, str) and _is_path_field(model, key):
            value = str(Path(value).expanduser().absolute())
        _set_path(tree, key, value)
    name = "config dict" if isinstance(source, dict) else str(source) if source is not None else "defaults"
    if overrides:
        name += f" with {override_option}"
    context = {"base_dir": found.resolve().parent if found is not None else None}
    try:
        return model.model_validate(tree, context=context)
    except ValidationError as err:
        raise ConfigError(format_validation_error(err, model, name)) from None


def dump_config(cfg: BaseModel, path: Path) -> None:
    """Write the fully resolved configuration; `--config` reads it back unchanged."""
    path.write_text(yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False))
