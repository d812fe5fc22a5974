"""The text the project generates (C, C++, DBC, CMake), one template file per artefact.

Templates live here, in one folder, and are rendered with ``render``: a generated file's text
is never assembled from f-strings in a module. Subfolders name the stage that renders them:
``export/`` (the policy and its step), ``firmware/`` (the link: DBC, codec, tables), ``plants/``
(a plant's controller C).
"""
from __future__ import annotations

from pathlib import Path
from string import Template

ROOT = Path(__file__).parent


def template(name: str) -> Template:
    """The template ``name`` (a path below this folder, e.g. ``"export/policy.c.in"``)."""
    path = ROOT / name
    if not path.is_file():
        raise FileNotFoundError(f"no template {name!r} in {ROOT}")
    return Template(path.read_text())


def render(name: str, **values: object) -> str:
    """The template ``name`` with every ``${key}`` replaced; a key missing from ``values`` is an
    error (KeyError naming it), so a template and its renderer cannot drift apart silently."""
    return template(name).substitute({k: str(v) for k, v in values.items()})
