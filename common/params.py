"""Every service's tunables as one validated parameter model, loaded from a file and its flags.

A service's ``params.py`` defines a :class:`Params` subclass: each field with its default, its unit
in brackets in its description (``"[m/s]"``) and its range. ``--params FILE`` (YAML or JSON, any
subset of the fields) overrides the defaults, the service's own flags override the file;
:func:`load_params` turns an unknown field, a value out of range or an unreadable file into a
usage error naming what is wrong. ``teleop params SERVICE`` prints the rows of :func:`rows` and,
with ``--yaml``/``--json``, a file to edit and pass back.
"""

from __future__ import annotations

import dataclasses
import difflib
import inspect
import json
import re
import typing
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TypeVar

import typer
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model

P = TypeVar("P", bound="Params")
_UNIT = re.compile(r"\[([^\]]+)\]")
#: Units named by a field's suffix (longest first), ahead of the description's first ``[unit]``,
#: which in a group of fields sharing one comment is the first field's.
_SUFFIX_UNITS = (
    ("_m_s2", "m/s²"),
    ("_rad_s2", "rad/s²"),
    ("_m_s", "m/s"),
    ("_rad_s", "rad/s"),
    ("_hz", "Hz"),
    ("_rad", "rad"),
    ("_deg", "°"),
    ("_m", "m"),
    ("_s", "s"),
)


class Params(BaseModel):
    """Base of the parameter models: unknown fields are errors, a loaded set never changes."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    @classmethod
    def from_file(cls: type[P], path: str | Path, base: dict[str, Any] | None = None) -> P:
        """Defaults, then ``base`` (a profile's values), overridden by a JSON (``.json``) or YAML
        file of field: value pairs."""
        text = Path(path).read_text()
        data = json.loads(text) if str(path).endswith(".json") else yaml.safe_load(text)
        data = data or {}
        if base and isinstance(data, dict):  # anything else is pydantic's to refuse
            data = {**base, **data}
        return cls.model_validate(data)

    def with_values(self: P, **values: Any) -> P:
        """A copy with ``values`` (field: value; None: keep this one's), validated as a whole."""
        given = {k: v for k, v in values.items() if v is not None}
        return self.model_validate({**self.model_dump(), **given}) if given else self


def load_params(
    model: type[P],
    path: Path | None,
    flag_names: dict[str, str] | None = None,
    base: dict[str, Any] | None = None,
    **flags: Any,
) -> P:
    """``model`` from ``--params path`` (None: the defaults), then the given ``flags`` (field:
    value, None when not given on the command line); a clear usage error for anything invalid.

    ``flag_names``: the option of a field whose flag is not ``--<field-with-dashes>``; ``base``:
    values under the file's (a profile's).
    """
    try:
        params = model.model_validate(base or {}) if path is None else model.from_file(path, base)
    except ValidationError as exc:
        raise typer.BadParameter(
            describe_errors(exc, model), param_hint=f"--params {path}"
        ) from None
    except (OSError, ValueError, yaml.YAMLError) as exc:  # unreadable, not JSON/YAML
        raise typer.BadParameter(f"cannot read it: {exc}", param_hint=f"--params {path}") from None
    try:
        return params.with_values(**flags)
    except ValidationError as exc:
        names = flag_names or {}
        hints = {str(e["loc"][0]) for e in exc.errors() if e["loc"] and e["loc"][0] in flags}
        hint = ", ".join(names.get(f, "--" + f.replace("_", "-")) for f in sorted(hints)) or None
        raise typer.BadParameter(describe_errors(exc, model), param_hint=hint) from None


def describe_errors(exc: ValidationError, model: type[BaseModel]) -> str:
    """One line per error: the field, what is wrong, the value given (close names for a typo)."""
    lines = []
    for error in exc.errors():
        field = ".".join(str(part) for part in error["loc"])
        if error["type"] == "extra_forbidden":
            close = difflib.get_close_matches(
                str(error["loc"][-1]), _names(model, error["loc"][:-1]), n=2
            )
            lines.append(
                f"unknown field {field!r}"
                + (
                    f" (did you mean {' or '.join(close)}?)"
                    if close
                    else f"; {model.__name__} has no such parameter"
                )
            )
        elif field:
            lines.append(f"{field}: {error['msg']} (got {error['input']!r})")
        else:  # a rule between fields
            lines.append(error["msg"].removeprefix("Value error, "))
    return "; ".join(lines)


def _names(model: type[BaseModel], loc: tuple) -> list[str]:
    for part in loc:
        annotation = (
            model.model_fields[str(part)].annotation if str(part) in model.model_fields else None
        )
        if not (inspect.isclass(annotation) and issubclass(annotation, BaseModel)):
            return []
        model = annotation
    return list(model.model_fields)


def param_help(model: type[BaseModel], field: str) -> str:
    """The help of a flag that sets ``field``: its description and the model's default."""
    info = model.model_fields[field]
    return (
        f"{info.description} (default {info.default}; "
        f"{model.__name__}.{field}, also in --params FILE)"
    )


class Row(typing.NamedTuple):
    """One parameter for a table: dotted name, value, default, unit, description."""

    name: str
    value: Any
    default: Any
    unit: str
    description: str


def rows(params: BaseModel, prefix: str = "") -> Iterator[Row]:
    """Every field of ``params``, nested models flattened as ``outer.inner``."""
    defaults = type(params)()
    for name, info in type(params).model_fields.items():
        value, default = getattr(params, name), getattr(defaults, name)
        if isinstance(value, BaseModel):
            yield from rows(value, f"{prefix}{name}.")
            continue
        description = info.description or ""
        yield Row(
            prefix + name, _plain(value), _plain(default), unit_of(name, description), description
        )


def unit_of(name: str, description: str) -> str:
    """A field's unit: by its name's suffix (``_m_s``),
    else the first ``[unit]`` of its description."""
    unit = next((u for suffix, u in _SUFFIX_UNITS if name.endswith(suffix)), None)
    if unit is None and (match := _UNIT.search(description)):
        unit = match.group(1)
    return unit or ""


def _plain(value: Any) -> Any:
    return (
        value.value
        if hasattr(value, "value")
        else list(value)
        if isinstance(value, tuple)
        else value
    )


def to_yaml(params: BaseModel, indent: str = "") -> str:
    """``params`` as a YAML file for ``--params``: each field under its description as a comment."""
    out = []
    data = params.model_dump(mode="json")
    for name, info in type(params).model_fields.items():
        for line in _wrap(info.description or ""):
            out.append(f"{indent}# {line}")
        value = getattr(params, name)
        if isinstance(value, BaseModel):
            out.append(f"{indent}{name}:")
            out.append(to_yaml(value, indent + "  ").rstrip("\n"))
        else:
            out.append(
                f"{indent}{name}: {json.dumps(data[name], ensure_ascii=False)}"
            )  # JSON is YAML
    return "\n".join(out) + "\n"


def _wrap(text: str, width: int = 96) -> list[str]:
    import textwrap

    return textwrap.wrap(text, width) if text else []


def model_of_dataclass(cls: type, name: str, **bounds: dict[str, Any]) -> type[Params]:
    """A parameter model with the fields, defaults and ``#:`` comments (as descriptions) of the
    dataclass ``cls``: a tuning dataclass of a pure module, exposed as parameters without a copy.

    Every field is finite and >= 0 unless ``bounds`` gives a field its own (``Field`` keywords).
    ``.to(cls)`` of an instance builds the dataclass.
    """
    docs = _attribute_comments(cls)
    hints = typing.get_type_hints(cls)
    fields = {
        f.name: (
            hints[f.name],
            Field(
                f.default,
                description=docs.get(f.name),
                **bounds.get(f.name, {"ge": 0, "allow_inf_nan": False}),
            ),
        )
        for f in dataclasses.fields(cls)
    }
    model = create_model(name, __base__=Params, __doc__=cls.__doc__, **fields)
    model.to = lambda self: cls(**self.model_dump())
    return model


def _attribute_comments(cls: type) -> dict[str, str]:
    """The ``#:`` comment above each field of a class (sphinx's convention); a field right after
    another, with none of its own, shares the one above (a group of fields)."""
    docs: dict[str, str] = {}
    comment: list[str] = []
    previous = None
    for line in inspect.getsource(cls).splitlines()[1:]:
        stripped = line.strip()
        if stripped.startswith("#:"):
            comment.append(stripped[2:].strip())
        elif stripped.startswith("#") and comment:
            comment.append(stripped[1:].strip())
        elif (match := re.match(r"(\w+)\s*:", stripped)) and not stripped.startswith(
            ("def ", "class ")
        ):
            docs[match.group(1)] = " ".join(comment) if comment else docs.get(previous, "")
            previous, comment = match.group(1), []
        else:
            comment = []
    return docs
