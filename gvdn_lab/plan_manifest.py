"""A plan folder's manifest: the sha256 of every file ``export-schedule`` wrote into it (``manifest.json``), so
that both sides run only the plan that was exported, code included.

``run_lab.py`` checks the manifest before it imports anything from the plan (its copy of ``plan_problems`` is
this function's source, copied in by export: a checker inside the checked package could be edited to pass);
``rollout-physics --schedule plan/`` checks it too, and that the plan's ``gvdn_lab`` is the installed one, so
the code the simulation proves safe is the code the lab runs. What it cannot see: a ``run_lab.py`` edited
together with the manifest (whoever may edit the runner may edit its check); the digests say the plan is
unchanged, not that it is good.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

MANIFEST_FILE = "manifest.json"
MANIFEST_SCHEMA = "gvdn.plan_manifest/1"
LAB_RUNS = "lab_runs"
"""The folder of the lab's reports inside a plan: written after export, never part of the manifest."""


def plan_problems(folder: object) -> list[str]:
    """What in the plan folder differs from its manifest: a file changed, missing or added, a link or a special
    file, a missing or broken manifest (empty: the plan is as exported). Standard library only, self-contained:
    ``run_lab.py`` carries this function's source."""
    import hashlib
    import json
    import os
    import stat

    folder = os.fspath(folder)
    try:
        fd = os.open(os.path.join(folder, "manifest.json"), os.O_RDONLY | os.O_NONBLOCK | os.O_NOFOLLOW)
    except OSError as exc:
        return [f"manifest.json: {exc.strerror or exc} (a plan folder export-schedule wrote has one)"]
    with os.fdopen(fd, "rb") as f:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return ["manifest.json is not a regular file"]
        data = f.read(2**20 + 1)
    try:
        manifest = json.loads(data)
        files = manifest["files"]
        assert manifest["schema"] == "gvdn.plan_manifest/1" and isinstance(files, dict)
        assert all(isinstance(k, str) and isinstance(v, str) for k, v in files.items())
    except (ValueError, KeyError, TypeError, AssertionError, RecursionError):
        return ["manifest.json is not a gvdn plan manifest"]
    found, problems, folders = {}, [], set()
    try:
        tree = list(os.walk(folder))
    except RecursionError:
        return ["the plan's folders nest too deeply to be a plan"]
    for root, dirs, names in tree:
        rel_root = os.path.relpath(root, folder)
        if rel_root == ".":
            dirs[:] = [d for d in dirs if d != "lab_runs"]  # the lab's reports, written after export
        for name in sorted(dirs + names):
            rel = name if rel_root == "." else f"{rel_root}/{name}".replace(os.sep, "/")
            if rel == "manifest.json":
                continue
            mode = os.lstat(os.path.join(root, name)).st_mode
            if stat.S_ISDIR(mode):
                folders.add(rel)
                continue
            if not stat.S_ISREG(mode):
                problems.append(f"{rel!r} is not a regular file")
            elif len(found) >= 1000:
                return [*problems, "the plan holds more than 1000 files"]
            else:
                found[rel] = os.path.join(root, name)
    for rel in sorted(set(files) - set(found)):
        problems.append(f"{rel!r} is missing")
    for rel in sorted(set(found) - set(files)):
        problems.append(f"{rel!r} was added")
    holding = {"/".join(f.split("/")[:k]) for f in files for k in range(1, f.count("/") + 1)}
    for rel in sorted(folders - holding):
        problems.append(f"the folder {rel!r} was added")
    for rel in sorted(set(found) & set(files)):
        digest = hashlib.sha256()
        try:
            fd = os.open(found[rel], os.O_RDONLY | os.O_NONBLOCK | os.O_NOFOLLOW)
        except OSError as exc:
            problems.append(f"{rel!r}: {exc.strerror or exc}")
            continue
        with os.fdopen(fd, "rb") as f:
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode) or st.st_size > 64 * 2**20:
                problems.append(f"{rel!r} is not a regular file of at most 64 MiB")
                continue
            for block in iter(lambda f=f: f.read(2**20), b""):
                digest.update(block)
        if digest.hexdigest() != files[rel]:
            problems.append(f"{rel!r} was changed")
    return problems


def manifest_of(files: dict[str, bytes]) -> dict[str, Any]:
    """The manifest of a plan made of ``files`` (path in the plan -> bytes)."""
    import hashlib

    return {"schema": MANIFEST_SCHEMA,
            "files": {name: hashlib.sha256(data).hexdigest() for name, data in sorted(files.items())}}


def manifest_text(files: dict[str, bytes]) -> str:
    return json.dumps(manifest_of(files), indent=1) + "\n"


def read_plan_files(folder: Path) -> dict[str, bytes]:
    """Every file of a plan folder by its path in the plan (what its manifest covers)."""
    out = {}
    for path in sorted(Path(folder).rglob("*")):
        rel = path.relative_to(folder).as_posix()
        if rel == MANIFEST_FILE or rel.split("/")[0] == LAB_RUNS or not path.is_file():
            continue
        out[rel] = path.read_bytes()
    return out
