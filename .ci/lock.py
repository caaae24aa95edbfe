"""Write the lock file from the environment this interpreter runs in (``make lock``).

Every installed distribution reached from the project's requirements (extras test + dev), from
pyproject.toml's build-system requirements and from pip is pinned to its exact version. Each pin
carries the environment markers of the requirement chains that brought it in (the ``extra ==``
clauses dropped), so that a package only some platform needs (pypardiso and the MKL runtime it
pulls in: x86_64, not macOS) is skipped elsewhere instead of failing the install. Requirements
whose marker is false here (a Windows-only colorama, ...) cannot be pinned from this machine;
they are listed at the end of the lock as comments, and pip resolves them from the ranges if a
platform needs them.

The lock's name, ``<date>-py<major.minor>-<hash of the pins>``, is its first line; README numbers
cite it. Run inside a fresh venv in which only ``pip install '.[test,dev]'`` was done.
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import importlib.metadata as md
import platform
import sys
import tomllib
from pathlib import Path

from packaging.markers import Marker
from packaging.requirements import Requirement
from packaging.specifiers import SpecifierSet
from packaging.utils import canonicalize_name

PROJECT = "chemcompact"
EXTRAS = ("test", "dev")


def _extra_value(term) -> str | None:
    """The extra name of an ``extra == "x"`` term, else None."""
    if not isinstance(term, tuple):
        return None
    lhs, _, rhs = term
    if type(lhs).__name__ == "Variable" and lhs.value == "extra":
        return str(rhs.value)
    if type(rhs).__name__ == "Variable" and rhs.value == "extra":
        return str(lhs.value)
    return None


def _is_extra(term) -> bool:
    return _extra_value(term) is not None


def _format(terms) -> str:
    out = []
    for t in terms:
        if isinstance(t, str):
            out.append(t)
        elif isinstance(t, list):
            out.append("(" + _format(t) + ")")
        else:
            out.append(" ".join(x.serialize() for x in t))
    return " ".join(out)


def platform_condition(marker: Marker | None) -> str | None:
    """The marker without its ``extra == ...`` clauses (None when nothing else is left).

    Only a top-level ``A and extra == "x"`` chain is split; an ``extra`` inside an ``or`` or a
    parenthesis is refused, since dropping it there would change the meaning."""
    if marker is None:
        return None
    terms = marker._markers
    if not any(_is_extra(t) for t in terms):
        cond = _format(terms)
    else:
        if "or" in terms:
            raise SystemExit(f"lock: cannot split the marker {marker!s}: write this pin by hand")
        kept = [t for t in terms if not isinstance(t, str) and not _is_extra(t)]
        if any("extra" in _format([t]) for t in kept if isinstance(t, list)):
            raise SystemExit(f"lock: cannot split the marker {marker!s}: write this pin by hand")
        cond = " and ".join(_format([t]) for t in kept)
    return cond or None


def _wanted(req: Requirement, extras: frozenset[str]) -> bool:
    """Whether the requirement's own ``extra ==`` clause (if any) names one of the requested extras."""
    names = [_extra_value(t) for t in (req.marker._markers if req.marker else [])]
    names = [canonicalize_name(n) for n in names if n is not None]
    return not names or any(n in {canonicalize_name(e) for e in extras} for n in names)


def _applies(req: Requirement, extras: frozenset[str]) -> bool:
    if req.marker is None:
        return True
    return any(req.marker.evaluate({"extra": e}) for e in (extras or {""}))


def resolve(root: Path) -> tuple[dict[str, md.Distribution], dict[str, set[frozenset[str]]], list[str]]:
    """Walk the requirement graph from the project: installed distributions, the set of marker
    chains that reach each one, and the requirements whose marker is false here."""
    dists = {canonicalize_name(d.metadata["Name"]): d for d in md.distributions()}
    pyproject = tomllib.loads((root / "pyproject.toml").read_text())
    build = pyproject["build-system"]["requires"]
    requires_python = SpecifierSet(pyproject["project"].get("requires-python", ""))
    todo = [(Requirement(f"{PROJECT}[{','.join(EXTRAS)}]"), frozenset(), "project")]
    todo += [(Requirement(r), frozenset(), "build-system") for r in build + ["pip"]]
    chains: dict[str, set[frozenset[str]]] = {}
    skipped, seen = [], set()
    while todo:
        req, chain, parent = todo.pop()
        name = canonicalize_name(req.name)
        if name not in dists:
            raise SystemExit(f"lock: {req} (needed by {parent}) is not installed here: if pyproject.toml gained "
                             "it, run `make lock`; a lock is written in a venv with `pip install '.[test,dev]'` done")
        if not req.specifier.contains(dists[name].version, prereleases=True):
            raise SystemExit(f"lock: {name} {dists[name].version} does not satisfy {req} (needed by {parent}): "
                             "run `make lock`")
        key = (name, frozenset(req.extras), chain)
        if key in seen:
            continue
        seen.add(key)
        if name != PROJECT:
            chains.setdefault(name, set()).add(chain)
        for sub in dists[name].requires or []:
            sreq = Requirement(sub)
            if not _wanted(sreq, frozenset(req.extras)):
                continue
            cond = platform_condition(sreq.marker)
            if not _applies(sreq, frozenset(req.extras)):
                if _possible(cond, requires_python):
                    skipped.append(f"{canonicalize_name(sreq.name)} (for {name}: {cond})")
                continue
            todo.append((sreq, chain | {cond} if cond else chain, name))
    return dists, chains, sorted(set(skipped))


def _possible(cond: str | None, requires_python: SpecifierSet) -> bool:
    """Whether a marker can hold on some Python the project supports (``python_version < "3.8"``
    cannot under ``requires-python >= 3.11``); other variables are taken to vary freely."""
    if cond is None or "python" not in cond.replace("platform_python_implementation", ""):
        return True
    versions = [f"3.{m}" for m in range(8, 30) if requires_python.contains(f"3.{m}.0")]
    m = Marker(cond)
    return any(m.evaluate({"python_version": v, "python_full_version": v + ".0"}) for v in versions) or \
        any(m.evaluate({"python_version": v, "python_full_version": v + ".0", "sys_platform": p})
            for v in versions for p in ("win32", "darwin", "linux"))


def marker_of(chains: set[frozenset[str]]) -> str | None:
    """OR over the chains of the AND of their conditions; None when one chain is unconditional."""
    if frozenset() in chains:
        return None
    ors = sorted(" and ".join(f"({c})" if " or " in c else c for c in sorted(ch)) for ch in chains)
    return ors[0] if len(ors) == 1 else " or ".join(f"({o})" for o in ors)


def check(lock: str, dists: dict[str, md.Distribution], chains: dict[str, set[frozenset[str]]]) -> None:
    """Exit with a one-line error unless the installed versions are the lock's pins for this platform."""
    want = {}
    for line in Path(lock).read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            req = Requirement(line)
            if req.marker is None or req.marker.evaluate():
                want[canonicalize_name(req.name)] = str(next(iter(req.specifier)).version)
    have = {n: dists[n].version for n in chains}
    diff = sorted(f"{n}: lock {want.get(n, '-')}, installed {have.get(n, '-')}"
                  for n in set(want) | set(have) if want.get(n) != have.get(n))
    if diff:
        raise SystemExit(f"lock: this environment is not {lock} ({'; '.join(diff)}): run `make setup`, "
                         "or `make lock` if pyproject.toml changed")
    print(f"{lock}: {Path(lock).read_text().splitlines()[0].split()[-1]} installed exactly ({len(want)} pins)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=".", help="project root (holds pyproject.toml)")
    ap.add_argument("--out", default="requirements.lock")
    ap.add_argument("--check", metavar="LOCK", help="only check that this environment is LOCK, exactly, "
                    "and meets every requirement of pyproject.toml (extras included)")
    args = ap.parse_args()
    root = Path(args.root)
    dists, chains, skipped = resolve(root)
    extra = sorted(set(dists) - set(chains) - {canonicalize_name(PROJECT)})
    if extra:
        raise SystemExit(f"lock: installed but not required by the project: {', '.join(extra)}: "
                         "use a fresh venv")
    if args.check:
        check(args.check, dists, chains)
        return
    pins = []
    for name in sorted(chains):
        m = marker_of(chains[name])
        pins.append(f"{name}=={dists[name].version}" + (f" ; {m}" if m else ""))
    body = "\n".join(pins) + "\n"
    digest = hashlib.sha256(body.encode()).hexdigest()[:8]
    py = f"{sys.version_info.major}.{sys.version_info.minor}"
    name = f"{datetime.date.today().isoformat()}-py{py}-{digest}"
    head = [
        f"# chemcompact lock {name}",
        "# Exact versions of every dependency (transitive included) that `make setup` and CI install;",
        "# re-resolve with `make lock` (a throwaway venv, pyproject.toml's ranges, extras test+dev).",
        f"# Resolved on CPython {platform.python_version()}, {platform.system()} {platform.machine()}; the name's hash",
        "# is sha256 of the pin lines. Markers come from the requirement chains (pypardiso: x86_64, not macOS).",
    ]
    tail = ["", "# Not pinned: required only where a marker false on this machine holds (pip resolves them there):"]
    tail += [f"#   {s}" for s in skipped] or ["#   (none)"]
    Path(args.out).write_text("\n".join(head) + "\n" + body + "\n".join(tail) + "\n")
    print(f"{args.out}: {name}, {len(pins)} pins, {len(skipped)} not pinned (marker false here)")


if __name__ == "__main__":
    main()
