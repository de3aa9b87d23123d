"""One line from a pydantic ValidationError: FILE: [section] key: what is wrong (did you mean …?)."""

from __future__ import annotations

import difflib
import math
import types
import typing
from typing import Annotated, Union

from pydantic import BaseModel, ValidationError


def _unwrap(tp):
    """The model class (or None) a value of annotation ``tp`` is validated by."""
    while True:
        origin = typing.get_origin(tp)
        if origin is Annotated:
            tp = typing.get_args(tp)[0]
        elif origin in (Union, types.UnionType):
            models = [a for a in typing.get_args(tp) if isinstance(a, type) and issubclass(a, BaseModel)]
            return models[0] if models else None
        else:
            return tp if isinstance(tp, type) and issubclass(tp, BaseModel) else None


def _container(tp):
    """For list[X] / dict[str, X] annotations: X (else None)."""
    while typing.get_origin(tp) is Annotated:
        tp = typing.get_args(tp)[0]
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        for a in typing.get_args(tp):
            inner = _container(a)
            if inner is not None:
                return inner
        return None
    if origin is list:
        return typing.get_args(tp)[0]
    if origin is dict:
        return typing.get_args(tp)[1]
    return None


def _walk(err_loc, data, model):
    """Follow ``err_loc`` through the data (dropping pydantic's union branch labels):
    (path of keys/indices, the model of the parent of the last element)."""
    path, cur, tp = [], data, model
    parent_model = model
    for i, part in enumerate(err_loc):
        last = i == len(err_loc) - 1
        if isinstance(cur, dict) and isinstance(part, str) and (part in cur or last):
            path.append(part)
            m = _unwrap(tp)
            parent_model = m
            if m is not None and part in m.model_fields:
                tp = m.model_fields[part].annotation
            else:
                tp = _container(tp)
            cur = cur.get(part)
        elif isinstance(cur, list) and isinstance(part, int) and 0 <= part < len(cur):
            path.append(part)
            tp = _container(tp)
            cur = cur[part]
        # else: a label pydantic adds for a branch of a union ('str', 'SquareReference', …)
    return path, parent_model, cur, tp


def _is_number_list(tp) -> bool:
    inner = _container(tp)
    while typing.get_origin(inner) is Annotated:
        inner = typing.get_args(inner)[0]
    return inner in (float, int)


def _section(path: list, data) -> tuple[str, str]:
    """('[hardware.joints.theta1]', 'kp') from a path: the section is the deepest table on
    the path, the key the rest (list items as #n, 1-based): ('[grid]', 'pitch_deg #1')."""
    cut, cur = 0, data
    for i, p in enumerate(path[:-1]):
        try:
            cur = cur[p]
        except (KeyError, IndexError, TypeError):
            break
        if isinstance(cur, dict):
            cut = i + 1

    def join(parts):
        text = ""
        for p in parts:
            text += f" #{p + 1}" if isinstance(p, int) else (("." if text else "") + str(p))
        return text.strip()

    section = f"[{join(path[:cut])}]" if cut else ""
    return section, join(path[cut:])


def _show(value) -> str:
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, (dict, list)):
        text = repr(value)
        return text if len(text) <= 40 else text[:37] + "…"
    return repr(value)


_TYPES = {
    "float_type": "must be a number", "float_parsing": "must be a number", "int_type": "must be a whole number",
    "int_from_float": "must be a whole number", "int_parsing": "must be a whole number",
    "string_type": "must be text (in quotes)", "bool_type": "must be true or false", "list_type": "must be a list",
    "dict_type": "must be a table", "model_type": "must be a table", "model_attributes_type": "must be a table",
}


# keys that were in the schema once: a robot file that still has one is told why it went
REMOVED_KEYS = {
    "filter_tau_s": "was removed: the driver no longer filters the tag pose; the trial loop filters it "
                    "for every backend (ControlGains.filter_alpha) — delete the line",
}


def describe_error(exc: ValidationError, data: dict, model: type[BaseModel], source: str) -> str:
    errs = exc.errors()
    # an unknown key is the likeliest cause of every other complaint about its table: report it first
    # and of the branches of a union (a reference is a path or a square table) the deepest
    errs.sort(key=lambda e: (e["type"] != "extra_forbidden", -len(e["loc"])))
    err = errs[0]
    path, parent, value, leaf = _walk(err["loc"], data, model)
    section, key = _section(path, data)
    where = f"{source}: " if source else ""
    kind, ctx = err["type"], err.get("ctx", {}) or {}
    if kind == "extra_forbidden" and str(key) in REMOVED_KEYS:
        return f"{where}{section + ' ' if section else ''}{key}: {REMOVED_KEYS[str(key)]}"
    if kind == "extra_forbidden":
        valid = list(parent.model_fields) if parent is not None else []
        near = _near(str(path[-1]) if path else str(key), valid)
        is_table = isinstance(value, dict)
        name = f"[{'.'.join(str(p) for p in path)}]" if is_table and all(isinstance(p, str) for p in path) else key
        if is_table and not section:
            hint = f" (did you mean [{near[0]}]?)" if near else f" (tables here: {', '.join(f'[{v}]' for v in valid)})"
            return f"{where}{name}: unknown table{hint}"
        hint = f" (did you mean {near[0]}?)" if near else (f" (valid: {', '.join(valid)})" if valid else "")
        return f"{where}{section + ' ' if section else ''}{key}: unknown key{hint}"
    if kind == "missing":
        if _unwrap(_field_annotation(parent, key)) is not None:
            table = ".".join(str(p) for p in path)
            return f"{where}missing [{table}] table (required)"
        return f"{where}{section + ' ' if section else ''}{key}: missing (required)"
    if kind == "finite_number":
        what = f"must be a finite number, not {_show(value)}"
    elif kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        op = {"greater_than": ">", "greater_than_equal": "≥", "less_than": "<", "less_than_equal": "≤"}[kind]
        bound = next(iter(ctx.values())) if ctx else ""
        what = f"must be {op} {bound:g}, not {_show(value)}" if isinstance(bound, (int, float)) else err["msg"]
    elif kind == "too_short" and ctx.get("min_length") == 1:
        what = "must be a non-empty list"
    elif kind in ("too_short", "too_long"):
        n = ctx.get("min_length") if kind == "too_short" else ctx.get("max_length")
        have = len(value) if hasattr(value, "__len__") else "?"
        what = (f"must have {'at least' if kind == 'too_short' else 'at most'} {n} entr{'y' if n == 1 else 'ies'}, "
                f"has {have}")
    elif kind == "literal_error":
        what = f"must be {ctx.get('expected', '')}, not {_show(value)}"
    elif kind == "list_type" and _is_number_list(leaf):
        what = f"must be a list of numbers, not {_show(value)}"
    elif kind in _TYPES:
        what = f"{_TYPES[kind]}, not {_show(value)}"
    else:
        what = err["msg"].rstrip(".")
        what = what[0].lower() + what[1:] if what else what
    if path and isinstance(path[-1], int) and not isinstance(value, (dict, list)) and " #" in key:
        # an item of a list of numbers: name the list, then the item
        key, _, item = key.rpartition(" #")
        of = f"{ctx.get('expected')}" if kind == "literal_error" else _ITEM_KIND.get(kind, "valid values")
        what = f"must be a list of {of} (item #{item} is {_show(value)})"
    return f"{where}{section + ' ' if section else ''}{key}: {what}"


_ITEM_KIND = {"float_type": "numbers", "float_parsing": "numbers", "finite_number": "finite numbers",
              "greater_than": "numbers > 0", "greater_than_equal": "numbers ≥ 0", "int_type": "whole numbers",
              "string_type": "texts", "int_from_float": "whole numbers"}


def _field_annotation(model, key):
    if model is None or key not in getattr(model, "model_fields", {}):
        return None
    return model.model_fields[key].annotation


def _near(name: str, valid) -> list[str]:
    """The valid name a typo most likely meant: close spelling, else a shortened name (kp → kp_task)."""
    valid = [str(v) for v in valid]
    close = difflib.get_close_matches(name, valid, n=1, cutoff=0.6)
    if close:
        return close
    low = name.lower()
    starts = [v for v in valid if len(low) >= 2 and (v.lower().startswith(low) or low.startswith(v.lower()))]
    return starts[:1]


def nearest(name: str, valid) -> str:
    """' (did you mean X?)' for the valid name nearest ``name``, or ''."""
    near = _near(str(name), valid)
    return f" (did you mean {near[0]}?)" if near else ""
