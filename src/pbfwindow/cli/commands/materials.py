"""`pbfwindow materials`: list the built-in materials or show one."""

from __future__ import annotations

import json

from ...materials import list_materials, load_material

NAME = "materials"
HELP = "list built-in materials, or print one as JSON"
ORDER = 90


def add_arguments(p):
    p.add_argument("material", nargs="?", help="material key or TOML path to show")


def run(args) -> int:
    if args.material is None:
        for key in list_materials():
            m = load_material(key)
            print(f"{key:12s} {m.name}")
        return 0
    print(json.dumps(load_material(args.material).model_dump(), indent=2))
    return 0
