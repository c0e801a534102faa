"""JSON to and from the report dataclasses, driven by their type hints.

:func:`decode` builds a dataclass from parsed JSON, checking each value
against its field's annotation (``float``, ``str``, ``list[X]``,
``dict[str, X]``, ``X | None``, nested dataclasses, ``Any``); a wrong or
missing value raises :class:`xval.symbolic.errors.DescriptionError` naming the
file and the dotted field.  Keys the schema does not know are ignored (a
newer writer may add some).  :func:`encode` is the inverse; it can leave out
the fields whose metadata marks them volatile.
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from functools import cache
from typing import Any, Union, get_args, get_origin

from xval.harness.jsonable import to_jsonable
from xval.symbolic.errors import DescriptionError


def is_volatile(f: dataclasses.Field) -> bool:
    """True for a timing or environment field (see :func:`xval.harness.report_schema.volatile`)."""
    return bool(f.metadata.get("volatile"))


@cache
def hints(cls: type) -> dict[str, Any]:
    """Resolved field annotations of a dataclass."""
    return typing.get_type_hints(cls)


def parse_json(text: str, source: str) -> dict[str, Any]:
    """Parse JSON text that must hold an object."""
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise DescriptionError(source, "(file)", f"expected a report.json written by `xval compare`; it is not JSON ({exc})") from None
    if not isinstance(data, dict):
        raise DescriptionError(source, "(file)", "expected a JSON object written by `xval compare`")
    return data


def _plain(obj: Any, keep_volatile: bool) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _plain(getattr(obj, f.name), keep_volatile) for f in dataclasses.fields(obj) if keep_volatile or not is_volatile(f)}
    if isinstance(obj, dict):
        return {k: _plain(v, keep_volatile) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v, keep_volatile) for v in obj]
    return obj


def encode(obj: Any, keep_volatile: bool = True, as_text: bool = True) -> Any:
    """JSON text (or, with ``as_text=False``, plain data) of a dataclass instance."""
    data = to_jsonable(_plain(obj, keep_volatile))
    return json.dumps(data, indent=1, allow_nan=False) + "\n" if as_text else data


def _fail(source: str, where: str, what: str, value: Any) -> DescriptionError:
    shown = json.dumps(value)[:60] if not isinstance(value, str) else repr(value[:60])
    return DescriptionError(source, where or "(top level)", f"expected {what}, got {shown}; regenerate the file with `xval compare`")


def decode(tp: Any, value: Any, source: str, where: str = "") -> Any:
    """``value`` (parsed JSON) as an instance of the annotation ``tp``."""
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin in (Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return decode(inner[0], value, source, where)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise _fail(source, where, "a JSON object", value)
        kwargs = {}
        for f in dataclasses.fields(tp):
            sub = f"{where}.{f.name}" if where else f.name
            if f.name in value:
                kwargs[f.name] = decode(hints(tp)[f.name], value[f.name], source, sub)
            elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise DescriptionError(source, sub, "missing; regenerate the file with `xval compare`")
        return tp(**kwargs)
    if origin is list:
        if not isinstance(value, list):
            raise _fail(source, where, "a list", value)
        (item,) = get_args(tp)
        return [decode(item, v, source, f"{where}[{i}]") for i, v in enumerate(value)]
    if origin is dict:
        if not isinstance(value, dict):
            raise _fail(source, where, "a JSON object", value)
        _, item = get_args(tp)
        return {str(k): decode(item, v, source, f"{where}.{k}") for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, bool):
            raise _fail(source, where, "true or false", value)
        return value
    if tp in (int, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or (tp is int and not isinstance(value, int)):
            raise _fail(source, where, "an integer" if tp is int else "a number", value)
        return tp(value)
    if tp is str:
        if not isinstance(value, str):
            raise _fail(source, where, "a string", value)
        return value
    raise TypeError(f"report_codec cannot decode the annotation {tp!r} ({where})")
