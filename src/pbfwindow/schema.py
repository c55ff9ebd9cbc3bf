"""Typed records: a pydantic base model whose bad input is an InputError, and its number fields.

Every result and settings record of the package (melt-pool rows, the laser and the
spreading windows, the sintering and mechanics settings, ...) derives from `Record`:

* validation errors become one InputError naming the field, the value and what is
  allowed, as the CLI expects (a field's `title`, when set, is its name in the
  message; `where` prefixes it, e.g. "melt pool row 3 column ");
* an InputError raised by a validator (e.g. the mesh parser) comes out unchanged;
* fields listed in `_omit_if_none` are left out of model_dump() while None, so
  optional parts of a JSON file stay absent instead of null;
* every float must be finite (a field that may hold an infinite bound says so).

`Number` and `Cell` are the number fields: finite floats within bounds, with the
project's wording ("must be a finite number > 0").  A `Cell` is a table cell that
may be empty (None, "" or NaN read as None).
"""

from __future__ import annotations

import argparse
import math
from typing import Annotated, Any, ClassVar, Optional

from pydantic import BaseModel, BeforeValidator, ConfigDict, ValidationError, model_serializer
from pydantic_core import PydanticCustomError

from .errors import InputError, from_validation, require_range

__all__ = ["Cell", "FINITE_INPUT", "LAYER_THICKNESS_MAX_M", "LayerThickness", "LayerThicknessMM", "Number", "Record",
           "arg_int", "arg_layer_thickness_mm", "arg_number", "check_layer_thickness_mm"]

#: The model config of every input record: unknown keys refused, and inf / NaN refused in every
#: float field (finite is part of every numeric field's range, also where a plain float is typed).
FINITE_INPUT = ConfigDict(extra="forbid", allow_inf_nan=False)


def _allowed(gt, ge, lt, le) -> str:
    """The rule in words: 'a finite number > 0', 'a finite number in [0, 1)', ..."""
    lo = (gt, "(") if gt is not None else (ge, "[") if ge is not None else None
    hi = (lt, ")") if lt is not None else (le, "]") if le is not None else None
    if lo and hi:
        return f"a finite number in {lo[1]}{lo[0]:g}, {hi[0]:g}{hi[1]}"
    if lo:
        return f"a finite number {'>' if gt is not None else '>='} {lo[0]:g}"
    if hi:
        return f"a finite number {'<' if lt is not None else '<='} {hi[0]:g}"
    return "a finite number"


def _number_check(gt, ge, lt, le, empty: str | None):
    rule = _allowed(gt, ge, lt, le)
    suffix = " or empty" if empty == "cell" else ""

    def check(v: Any):
        if v is None or (isinstance(v, str) and not v.strip()):
            if empty:
                return None
            raise PydanticCustomError("missing", "must be present")
        if isinstance(v, bool):
            raise PydanticCustomError("number", "must be a number")
        try:
            x = float(v)
        except (TypeError, ValueError):
            raise PydanticCustomError("number", "must be a number") from None
        if empty == "cell" and math.isnan(x):
            return None
        ok = (math.isfinite(x) and (gt is None or x > gt) and (ge is None or x >= ge)
              and (lt is None or x < lt) and (le is None or x <= le))
        if not ok:
            raise PydanticCustomError("number", "must be {rule}", {"rule": rule + suffix})
        return x

    return check


def Number(*, gt=None, ge=None, lt=None, le=None, optional: bool = False):  # noqa: N802 (a type)
    """A finite float field within the bounds (bools are not numbers); optional: None allowed."""
    check = BeforeValidator(_number_check(gt, ge, lt, le, "none" if optional else None))
    return Annotated[Optional[float], check] if optional else Annotated[float, check]


def Cell(*, gt=None, ge=None, lt=None, le=None):  # noqa: N802 (a type)
    """A number cell of a table that may be empty: None, "" or NaN are read as None."""
    return Annotated[Optional[float], BeforeValidator(_number_check(gt, ge, lt, le, "cell"))]


#: the one range of a powder layer's thickness, at every entry point: (0, 5 mm] (a polymer machine
#: spreads 0.06-0.2 mm; 5 mm leaves room).  A spreading run adds the rule that the layer is thicker
#: than the powder's smallest particle (spreading.dem.scenario.check_thickness), checked up front too.
LAYER_THICKNESS_MAX_M = 5e-3


def LayerThickness(*, optional: bool = False):  # noqa: N802 (a type)
    """A layer thickness in metres (SI, inside the package)."""
    return Number(gt=0, le=LAYER_THICKNESS_MAX_M, optional=optional)


def LayerThicknessMM():  # noqa: N802 (a type)
    """A layer thickness in millimetres (at the edges: case files, tables, window records)."""
    return Number(gt=0, le=LAYER_THICKNESS_MAX_M * 1e3)


def check_layer_thickness_mm(field: str, value) -> float:
    """A layer thickness given in mm by a caller (a design point, a flag of the API), checked
    against the one range; returns it as a float in mm."""
    return require_range(field, value, 0.0, LAYER_THICKNESS_MAX_M * 1e3, lo_open=True)


def arg_number(*, gt=None, ge=None, lt=None, le=None):
    """An argparse `type` for a number flag with the same rule as `Number` (finite, within bounds):
    a bad value is argparse's one-line error (exit 2) naming the flag, the value and the range."""
    return _number_parser(_number_check(gt, ge, lt, le, None), "number")


def arg_layer_thickness_mm():
    """The argparse `type` of a --...thickness-mm flag: the one layer-thickness range, in mm (the
    flag's unit, so that a refusal speaks it)."""
    return _number_parser(_number_check(0.0, None, None, LAYER_THICKNESS_MAX_M * 1e3, None), "layer thickness",
                          " (a layer thickness, in mm)")


def _number_parser(check, name: str, what: str = ""):
    """An argparse `type` from a Number check: a refusal is one line naming the value and the
    range (and `what` the flag is)."""

    def parse(text: str) -> float:
        try:
            return check(text)
        except PydanticCustomError as exc:
            raise argparse.ArgumentTypeError(f"{text!r} is invalid: {exc.message()}{what}") from None

    parse.__name__ = name
    return parse


def arg_int(*, ge=None, le=None):
    """An argparse `type` for an integer flag within [ge, le] (one-line error, exit 2)."""
    rule = ("an integer" + (f" in [{ge}, {le}]" if ge is not None and le is not None else
                            f" >= {ge}" if ge is not None else f" <= {le}" if le is not None else ""))

    def parse(text: str) -> int:
        try:
            v = int(str(text).strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is invalid: must be {rule}") from None
        if (ge is not None and v < ge) or (le is not None and v > le):
            raise argparse.ArgumentTypeError(f"{text!r} is invalid: must be {rule}")
        return v

    parse.__name__ = "integer"
    return parse


def input_error(exc: ValidationError, model: type[BaseModel], where: str = "") -> InputError:
    """The first error of a validation as an InputError, fields named by their titles."""
    err = exc.errors()[0]
    names = {}
    if err["loc"] and isinstance(err["loc"][0], str):
        info = model.model_fields.get(err["loc"][0])
        if info is not None and info.title:
            names[err["loc"][0]] = info.title
    out = from_validation(exc, where, names=names)
    if err["type"] == "missing":          # pydantic's "Field required", in the package's words
        return InputError(out.field, None, "must be present")
    return out


class _RecordType(type(BaseModel)):
    """Construction (Record(...)) turns a ValidationError into an InputError.  (A metaclass,
    not __init__: pydantic calls a custom __init__ inside validation, nested records included,
    which would convert their errors before the outer record can name their location.)"""

    def __call__(cls, *args, **kwargs):
        try:
            return super().__call__(*args, **kwargs)
        except ValidationError as exc:
            raise input_error(exc, cls) from None


class Record(BaseModel, metaclass=_RecordType):
    """Base of the package's typed records (see the module doc)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    _omit_if_none: ClassVar[frozenset[str]] = frozenset()

    @classmethod
    def model_validate(cls, obj, *, where: str = "", **kw):
        """Validate `obj` (a mapping or a record); errors name their field after `where`."""
        try:
            return super().model_validate(obj, **kw)
        except ValidationError as exc:
            raise input_error(exc, cls, where) from None

    @model_serializer(mode="wrap")
    def _drop_absent(self, handler):
        data = handler(self)
        if self._omit_if_none and isinstance(data, dict):
            for key in self._omit_if_none:
                if key in data and data[key] is None:
                    del data[key]
        return data
