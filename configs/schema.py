"""The foundation every configuration model stands on: the strict base class, the path and
range types, the safe YAML reader and the bounded repr used in error lines.

Everything here is imported by sensing/, envs/, agents/ and hardware/ alike, so it imports
nothing of the project (see docs/architecture.md).
"""

from __future__ import annotations

import math
import reprlib
import types
import typing
from pathlib import Path
from typing import Annotated, Any

import yaml
from pydantic import AfterValidator, BaseModel, ConfigDict, ValidationInfo, model_validator

MAX_YAML_DEPTH = 32  # sections nest 4 deep; deeper input is an attack or a mistake
MAX_INT_DIGITS = 30  # no setting is a 30-digit integer
MAX_REPR_CHARS = 80


class ConfigError(ValueError):
    """A configuration value is wrong; the message is one line for the user."""


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxtuple, _REPR.maxdict = 2, 6, 6, 6
_REPR.maxstring, _REPR.maxother, _REPR.maxlong = 40, 40, 40


def short_repr(value: Any) -> str:
    """repr() of a value a user wrote, bounded: error lines never print a whole input."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 100:
        return f"<integer of about {int(value.bit_length() * math.log10(2)) + 1} digits>"
    try:
        text = _REPR.repr(value)
    except ValueError:  # an integer past Python's str-conversion limit inside a container
        text = f"<{type(value).__name__}>"
    return text if len(text) <= MAX_REPR_CHARS else text[: MAX_REPR_CHARS - 3] + "..."


class _SafeLoader(yaml.SafeLoader):
    """SafeLoader that refuses aliases (a 470-byte alias bomb expands to gigabytes), nesting
    deeper than MAX_YAML_DEPTH (the composer recurses) and integers longer than
    MAX_INT_DIGITS digits (Python refuses to convert past 4300)."""

    _depth = 0

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node | None:
        if self.check_event(yaml.AliasEvent):
            mark = self.peek_event().start_mark
            raise ConfigError(f"line {mark.line + 1}: YAML aliases (*name) are not allowed in a config")
        if self._depth >= MAX_YAML_DEPTH:
            mark = self.peek_event().start_mark
            raise ConfigError(f"line {mark.line + 1}: nested deeper than {MAX_YAML_DEPTH} levels")
        self._depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    @staticmethod
    def _refuse_sexagesimal(node: yaml.ScalarNode) -> None:
        """YAML 1.1 reads `1:40` as 100 (base 60): a time or ratio typed unquoted would become
        a number nobody meant."""
        if ":" in str(node.value):
            raise ConfigError(
                f"line {node.start_mark.line + 1}: {str(node.value)[:40]} is a base-60 number in YAML 1.1 "
                "(1:40 reads as 100); write the number itself, or quote it as text"
            )

    def construct_yaml_float(self, node: yaml.ScalarNode) -> float:
        self._refuse_sexagesimal(node)
        return super().construct_yaml_float(node)

    def construct_yaml_int(self, node: yaml.ScalarNode) -> int:
        self._refuse_sexagesimal(node)
        digits = sum(ch.isdigit() for ch in str(node.value))
        if digits > MAX_INT_DIGITS:
            raise ConfigError(
                f"line {node.start_mark.line + 1}: an integer of {digits} digits (at most {MAX_INT_DIGITS})"
            )
        return super().construct_yaml_int(node)


_SafeLoader.add_constructor("tag:yaml.org,2002:int", _SafeLoader.construct_yaml_int)
_SafeLoader.add_constructor("tag:yaml.org,2002:float", _SafeLoader.construct_yaml_float)


def _too_deep_line(text: str) -> int | None:
    """The line where [ and { nest deeper than MAX_YAML_DEPTH, outside quotes and comments
    (PyYAML's scanner is quadratic in that depth, so this is checked before parsing)."""
    depth, quote, line, previous = 0, "", 1, " "
    chars = iter(text)
    for ch in chars:
        if ch == "\n":
            line += 1
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and previous in " \t\n":
            for skipped in chars:  # the comment, to its line end
                if skipped == "\n":
                    line += 1
                    break
        elif ch in "[{":
            depth += 1
            if depth > MAX_YAML_DEPTH:
                return line
        elif ch in "]}":
            depth = max(0, depth - 1)
        previous = ch
    return None


def positive_number(value: Any) -> bool:
    """True for a finite int or float > 0 read from a file (not a bool, a string, NaN or inf)."""
    number = isinstance(value, int | float) and not isinstance(value, bool)
    return number and math.isfinite(value) and value > 0


def safe_load_yaml(text: str, source: str) -> Any:
    """Parse YAML text; any problem is a one-line ConfigError starting with `source`."""
    deep = _too_deep_line(text)
    if deep is not None:
        raise ConfigError(f"{source}: line {deep}: nested deeper than {MAX_YAML_DEPTH} levels")
    try:
        return yaml.load(text, Loader=_SafeLoader)  # noqa: S506 - _SafeLoader is a SafeLoader
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{source}: not valid YAML: {where}{problem}") from None


def _resolve_relative(path: Path, info: ValidationInfo) -> Path:
    base = (info.context or {}).get("base_dir")
    path = Path(path).expanduser()
    return path if base is None or path.is_absolute() else Path(base) / path


# A path inside a YAML file: relative paths resolve against the directory of that file (the
# loader passes it as the validation context); built in code, a path stays as given.
RelPath = Annotated[Path, AfterValidator(_resolve_relative)]


def resolve_reference(value: str, info: ValidationInfo) -> str:
    """A name of a packaged file ("randomised") stays a name; a YAML path given in a YAML
    file resolves against that file's directory, as RelPath does."""
    if Path(value).suffix in (".yaml", ".yml"):
        return str(_resolve_relative(Path(value), info))
    return value


# A reference to another YAML file: a packaged name or a path (see `resolve_reference`).
ConfigReference = Annotated[str, AfterValidator(resolve_reference)]

# A [low, high] pair: StrictModel checks every field of this shape is ordered.
Range = tuple[float, float]


def _holds_range(annotation: Any) -> bool:
    if annotation == Range:
        return True
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return any(_holds_range(a) for a in typing.get_args(annotation))
    return False


def _first_non_finite(value: Any, where: str) -> str | None:
    """The dotted place of the first inf or NaN inside a free-form value (dicts, lists)."""
    if isinstance(value, float) and not math.isfinite(value):
        return where
    if isinstance(value, dict):
        items: typing.Iterable = value.items()
    elif isinstance(value, list | tuple):
        items = enumerate(value)
    else:
        return None
    for key, item in items:
        found = _first_non_finite(item, f"{where}.{key}")
        if found:
            return found
    return None


# Where a section keeps its root's check across sections (`watch_assignments`): a key of the
# instance's __dict__ that is no field, so that dumps, copies' fields and equality ignore it.
_ROOT_CHECK = "__root_check__"


def _sections(value: Any) -> typing.Iterator[StrictModel]:
    """The sections directly inside a field's value (itself, or in a list or dict)."""
    if isinstance(value, StrictModel):
        yield value
    elif isinstance(value, list | tuple):
        for item in value:
            yield from _sections(item)
    elif isinstance(value, dict):
        for item in value.values():
            yield from _sections(item)


class StrictModel(BaseModel):
    """Base for every config section: unknown keys are errors, values are validated on set,
    every float is finite (inf and NaN are refused, also inside free-form dicts) and every
    `Range` field is an ordered [low, high] pair. Under a root that watches its assignments
    (`watch_assignments`), an assignment to any section is checked across the whole
    configuration, and undone if it fails."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)

    def __setattr__(self, name: str, value: Any) -> None:
        check = self.__dict__.get(_ROOT_CHECK)
        if check is None or name not in type(self).model_fields:
            super().__setattr__(name, value)
            return
        before, was_set = self.__dict__[name], name in self.model_fields_set
        super().__setattr__(name, value)
        try:
            check()
        except BaseException:
            self.__dict__[name] = before
            if not was_set:
                self.model_fields_set.discard(name)
            raise
        for section in _sections(self.__dict__[name]):  # a new section is watched as well
            section.watch_assignments(check)

    def watch_assignments(self, check: typing.Callable[[], None]) -> None:
        """Every later assignment in this section, or in any under it, runs `check` (the root's
        checks across sections)."""
        self.__dict__[_ROOT_CHECK] = check
        for name in type(self).model_fields:
            for section in _sections(self.__dict__.get(name)):
                section.watch_assignments(check)

    @model_validator(mode="after")
    def _finite_and_ordered(self) -> StrictModel:
        for name, field in type(self).model_fields.items():
            value = getattr(self, name)
            if _holds_range(field.annotation) and isinstance(value, tuple) and value[0] > value[1]:
                raise ValueError(f"{name}={list(value)}: a [low, high] range, low must not exceed high")
            if not isinstance(value, BaseModel):
                place = _first_non_finite(value, name)
                if place:
                    raise ValueError(f"{place}: must be a finite number, not inf or NaN")
        return self
