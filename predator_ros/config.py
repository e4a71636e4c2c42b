"""The one configuration mechanism: every config section is a `ConfigModel`, a frozen pydantic model whose fields
carry their description and range (`Field(description=..., ge=..., le=...)`) and whose choices are `Literal`s.

Models are strict: unknown keys, wrong types (no "yes" for a bool, no 2.5 for an int; an int is fine for a float)
and values out of range raise one `ConfigError` that names every bad key. They are validated once, when built
(`Model(...)`, `Model.from_dict`, `Model.from_yaml`, `model.replace(...)`, `with_updates`), and are immutable after,
so hot paths read plain attributes. `parameter_specs` walks a model for the ROS parameter descriptors and the README
parameter table.
"""

from __future__ import annotations

import types
import typing
from pathlib import Path
from typing import Any, Literal, NamedTuple, Self, Union

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError, model_validator
from pydantic.fields import FieldInfo


class ConfigError(ValueError):
    """A configuration value is unknown, of the wrong type or out of range; the message says which.
    `problems`: one line per bad key when the model's validation found them (else empty)."""

    def __init__(self, message: str, problems: list[str] | None = None):
        super().__init__(message)
        self.problems = problems or []


class ConfigModel(BaseModel):
    """Base of every config section: strict, closed to unknown keys, immutable."""

    model_config = ConfigDict(strict=True, extra="forbid", frozen=True)

    def __init__(self, **values: Any) -> None:
        try:
            super().__init__(**values)
        except ValidationError as error:
            raise explain(error, type(self)) from None

    # Marks this __init__ as pydantic's own, so nested sections are validated by pydantic-core in one pass (one
    # error listing every bad key) instead of through this __init__ (one error per section, wrapped).
    __init__.__pydantic_base_init__ = True

    @model_validator(mode="before")
    @classmethod
    def _empty_sections(cls, values: Any) -> Any:
        """YAML reads a section with nothing under it (`loop:`) as null: take it as all defaults."""
        if not isinstance(values, dict):
            return values
        return {key: {} if value is None and _section_type(cls, key) else value for key, value in values.items()}

    @classmethod
    def from_dict(cls, values: dict | None) -> Self:
        """The validated model of nested plain values (e.g. YAML); raises ConfigError."""
        try:
            return cls.model_validate(values or {})
        except ValidationError as error:
            raise explain(error, cls) from None

    @classmethod
    def from_yaml(cls, path: str | Path, section: str | None = None) -> Self:
        """The validated model of a YAML file, or of one top-level `section` of it."""
        return cls.from_dict(load_yaml(path, section))

    def to_dict(self) -> dict:
        return self.model_dump()

    def to_yaml(self, path: str | Path) -> None:
        Path(path).write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))

    def replace(self, **changes: Any) -> Self:
        """A validated copy with some fields changed (pydantic's model_copy does not validate)."""
        return type(self)(**{**dict(self), **changes})


def load_yaml(path: str | Path, section: str | None = None) -> dict:
    """The mapping a YAML config file holds ({} when empty), or its top-level `section`."""
    values = yaml.safe_load(Path(path).read_text()) or {}
    if section is not None:
        values = values.get(section) or {}
    if not isinstance(values, dict):
        raise ConfigError(f"{path}: expected a mapping of config keys, got {values!r}")
    return values


def with_updates(config: ConfigModel, updates: dict[str, Any]) -> ConfigModel:
    """A validated copy with dotted-name overrides, e.g. {"loop.search_radius": 30.0} (runtime parameters)."""
    nested = config.to_dict()
    for name, value in updates.items():
        *sections, key = name.split(".")
        level = nested
        for section in sections:
            level = level.setdefault(section, {})
            if not isinstance(level, dict):
                raise ConfigError(f"unknown key {name}: {section} is not a section")
        level[key] = value
    return type(config).from_dict(nested)


class ParameterSpec(NamedTuple):
    name: str  # dotted, e.g. "keyframe.distance"
    default: Any
    type: type
    range: tuple | None  # inclusive (low, high), where the field has both bounds
    choices: tuple | None
    description: str


def parameter_specs(config: ConfigModel, prefix: str = "") -> list[ParameterSpec]:
    """Every leaf field of `config`, depth first in declaration order, named by its alias where it has one."""
    specs = []
    for name, info in type(config).model_fields.items():
        value, key = getattr(config, name), prefix + (info.alias or name)
        if isinstance(value, ConfigModel):
            specs += parameter_specs(value, key + ".")
            continue
        choices = typing.get_args(info.annotation) if typing.get_origin(info.annotation) is Literal else None
        low, high = _bound(info, "ge"), _bound(info, "le")
        specs.append(
            ParameterSpec(
                key,
                value,
                type(choices[0]) if choices else info.annotation,
                None if low is None or high is None else (low, high),
                choices,
                info.description or "",
            )
        )
    return specs


def explain(error: ValidationError, model: type[BaseModel]) -> ConfigError:
    """pydantic's errors as one line per bad key, e.g. 'loop.max_candidates: 0 is outside [1, 100] (...)'."""
    lines = [_explain_one(problem, model) for problem in error.errors(include_url=False)]
    return ConfigError(f"invalid {model.__name__}:\n  " + "\n  ".join(lines), lines)


_EXPECTED = {
    "int_type": "int",
    "float_type": "float",
    "bool_type": "bool",
    "string_type": "str",
    "model_type": "a mapping",
    "dict_type": "a mapping",
    "list_type": "a list",
    "tuple_type": "a tuple",
}
_BOUNDS = {"greater_than", "greater_than_equal", "less_than", "less_than_equal"}


def _explain_one(problem: dict, model: type[BaseModel]) -> str:
    loc, kind, value = problem["loc"], problem["type"], problem.get("input")
    name = ".".join(map(str, loc)) or model.__name__
    owner, info = _resolve(model, loc)
    if kind == "extra_forbidden":
        known = ", ".join(f.alias or n for n, f in owner.model_fields.items()) if owner else ""
        if len(loc) == 1 and owner is model and all(_section_type(model, n) for n in model.model_fields):
            return f"unknown config section {loc[0]!r}; known: {known}"
        return f"unknown key {name}; known: {known}"
    if kind in _BOUNDS and info is not None:
        value = float(value) if info.annotation is float else value  # -3 given for a float reads -3.0
        return f"{name}: {value!r} is outside {_range_text(info)}" + (
            f" ({info.description})" if info.description else ""
        )
    if kind == "literal_error" and info is not None:
        return f"{name}: {value!r} is not one of {', '.join(map(str, typing.get_args(info.annotation)))}"
    if kind in _EXPECTED:
        return f"{name}: expected {_EXPECTED[kind]}, got {value!r}"
    if kind == "value_error":
        return f"{name}: {problem['ctx']['error']}"
    return f"{name}: {problem['msg']}"


def _resolve(model: type[BaseModel], loc: tuple) -> tuple[type[BaseModel] | None, FieldInfo | None]:
    """(the model owning the last key of `loc`, that key's field), skipping list indices and dict keys."""
    kind, owner, info = model, None, None
    for part in loc:
        if isinstance(kind, type) and issubclass(kind, BaseModel):
            owner = kind
            info = next((f for n, f in kind.model_fields.items() if part in (n, f.alias)), None)
            if info is None:
                return owner, None
            kind = _unwrap(info.annotation)
        else:  # a list or dict of sections: the part is an index or a key, not a field
            kind, info = (_unwrap(typing.get_args(kind)[-1]) if typing.get_args(kind) else None), None
    return owner, info


def _unwrap(annotation):
    """The section type inside `Section | None`, else the annotation itself."""
    if typing.get_origin(annotation) in (Union, types.UnionType):
        members = [a for a in typing.get_args(annotation) if a is not type(None)]
        return members[0] if len(members) == 1 else annotation
    return annotation


def _section_type(model: type[BaseModel], name: str) -> bool:
    info = model.model_fields.get(name)
    kind = _unwrap(info.annotation) if info else None
    return isinstance(kind, type) and issubclass(kind, BaseModel)


def _bound(info: FieldInfo, kind: str):
    return next((getattr(m, kind) for m in info.metadata if hasattr(m, kind)), None)


def _range_text(info: FieldInfo) -> str:
    ge, gt, le, lt = (_bound(info, kind) for kind in ("ge", "gt", "le", "lt"))
    low = f"[{ge}" if ge is not None else f"({'-inf' if gt is None else gt}"
    high = f"{le}]" if le is not None else f"{'inf' if lt is None else lt})"
    return f"{low}, {high}"


__all__ = ["ConfigError", "ConfigModel", "ParameterSpec", "explain", "load_yaml", "parameter_specs", "with_updates"]
