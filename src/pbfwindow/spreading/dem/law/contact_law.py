"""A contact law by name: its sub-models, its pair-table columns, its history layout, its key."""


from __future__ import annotations

import hashlib
import importlib
from functools import lru_cache
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, model_validator

from .key import LawKey
from .registry import SUBMODELS
from .submodel import SLOTS, PairInput, SubModel

#: history slot of the contact-active flag (1 while the pair is in contact)
ACTIVE = 0


@lru_cache(maxsize=None)
def submodels() -> dict[str, dict[str, SubModel]]:
    """slot -> {name: sub-model}, from the registry."""
    out: dict[str, dict[str, SubModel]] = {s: {} for s in SLOTS}
    for mod in SUBMODELS:
        m = importlib.import_module(f".{mod}", __package__).MODEL
        if m.name in out[m.slot]:
            raise ValueError(f"two {m.slot} sub-models are named {m.name!r}")
        out[m.slot][m.name] = m
    return out


@lru_cache(maxsize=None)
def _source_hash() -> str:
    """A digest of this package's sources: part of the kernels' key, so that a numba cache
    compiled against other sub-model code is never reused."""
    h = hashlib.sha256()
    for p in sorted(Path(__file__).parent.glob("*.py")):
        h.update(p.read_bytes())
    return h.hexdigest()[:12]


class ContactLaw(BaseModel):
    """One sub-model per slot, by name (a case's `[contact]` table)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    normal: str = "hertz"
    cohesion: str = "jkr"
    damping: str = "viscoelastic"
    tangential: str = "mindlin"
    rolling: str = "constant"

    @model_validator(mode="after")
    def _known(self):
        reg = submodels()
        for slot in SLOTS:
            name = getattr(self, slot)
            if name not in reg[slot]:
                raise ValueError(f"{slot} sub-model {name!r} is unknown; known: {sorted(reg[slot])}")
        req = reg["cohesion"][self.cohesion].requires
        if req is not None and self.normal not in req:
            raise ValueError(f"cohesion {self.cohesion!r} needs the normal model {' or '.join(req)}, "
                             f"not {self.normal!r}")
        return self

    # ------------------------------------------------------------------ layout
    def model(self, slot: str) -> SubModel:
        return submodels()[slot][getattr(self, slot)]

    @property
    def columns(self) -> tuple[str, ...]:
        """The pair table's columns: every sub-model's coefficients, in slot order, once."""
        out: list[str] = []
        for slot in SLOTS:
            out += [c for c in self.model(slot).coefficients if c not in out]
        return tuple(out)

    def column(self, name: str) -> int:
        return self.columns.index(name)

    def coefficient_columns(self, slot: str) -> tuple[int, ...]:
        """The columns of a sub-model's coefficients, in the order it declares them."""
        return tuple(self.column(c) for c in self.model(slot).coefficients)

    def history_offset(self, slot: str) -> int:
        """The first history slot of a sub-model (slot ACTIVE comes first)."""
        off = ACTIVE + 1
        for s in SLOTS:
            if s == slot:
                return off
            off += self.model(s).history
        raise KeyError(slot)

    @property
    def history_size(self) -> int:
        return ACTIVE + 1 + sum(self.model(s).history for s in SLOTS)

    @property
    def key(self) -> str:
        """What the compiled kernels specialise on: the names and the sources' digest."""
        return "+".join(getattr(self, s) for s in SLOTS) + "@" + _source_hash()

    @property
    def token(self) -> LawKey:
        """The law as the kernels take it."""
        return LawKey(self.key)

    @classmethod
    def from_key(cls, key: str) -> "ContactLaw":
        return cls(**dict(zip(SLOTS, key.split("@")[0].split("+"))))

    # ------------------------------------------------------------------ coefficients
    def pair_row(self, pair: PairInput) -> np.ndarray:
        """One pair's coefficients, in column order."""
        vals: dict[str, float] = {}
        for slot in SLOTS:
            for name, fn in self.model(slot).coefficients.items():
                v = float(fn(pair))
                if name in vals and vals[name] != v:
                    raise ValueError(f"coefficient {name!r} differs between the sub-models of {self}")
                vals[name] = v
        return np.array([vals[c] for c in self.columns])

    def normal_stiffness(self, par_row: np.ndarray, delta: float, R: float) -> float:
        """The normal stiffness S_n of one contact (pair-table row par_row) at overlap delta and
        effective radius R, as the damping sees it (from Python: no compile)."""
        nm, co = self.model("normal"), self.model("cohesion")
        a = (co.radius or nm.radius).py_func(par_row, self.coefficient_columns("cohesion"), delta, R)
        return float(nm.stiffness.py_func(par_row, self.coefficient_columns("normal"), a, delta, R))

    def pulloff_reach(self, par: np.ndarray, r_max: float) -> float:
        """Largest |pull-off overlap| over the pair table for radii <= r_max: how far beyond touch
        a contact can last (the neighbour list must reach that far)."""
        overlap = self.model("cohesion").pulloff_overlap.py_func    # a few pairs: no compile
        c = self.coefficient_columns("cohesion")
        return max((-overlap(par[i, j], c, r_max) for i in range(par.shape[0])
                    for j in range(par.shape[1])), default=0.0)


DEFAULT_LAW = ContactLaw()
