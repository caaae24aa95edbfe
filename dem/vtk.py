"""VTK output for ParaView: particles, contacts, walls, and a ``.pvd`` time series.

Plain arrays in, XML VTK files out (``.vtu`` unstructured grids via meshio), every
file written atomically through :func:`chemcompact_core.atomic.atomic_path`.

* :func:`write_particles` -- one vertex per grain with ``radius`` (use ParaView's
  "Glyph" filter, scale by ``radius`` x 2 for the diameter), ``velocity``, ``force``,
  ``stress`` (per-grain Love-Weber tensor, 9 components row-major, see
  :func:`dem.measure.particle_stress`), ``material`` and any extra arrays.
* :func:`write_contacts` -- one line cell per contact, centre to centre, with
  ``normal_force``, ``overlap`` and any per-contact state arrays.
* :func:`write_walls` -- the box outline (or a cylinder's rims and generators) as lines.
* :class:`PVDSeries` -- appends ``(time, file)`` entries and rewrites the ``.pvd``
  collection atomically after each one.

2-D data are padded to 3 components (z = 0) so ParaView treats vectors and tensors
as such.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from chemcompact_core.atomic import atomic_path, write_text
from chemcompact_core.errors import require


def _pad3(a, n, name):
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        a = a.reshape(n, -1)
    require(a.shape[0] == n and a.ndim == 2 and a.shape[1] in (1, 2, 3),
            f"{name} has shape {a.shape}: give an (N, dim) array for N = {n}")
    if a.shape[1] == 3:
        return np.ascontiguousarray(a)
    out = np.zeros((n, 3))
    out[:, : a.shape[1]] = a
    return out


def _tensor9(s, n, name="stress"):
    s = np.asarray(s, dtype=float)
    if s.ndim == 2 and s.shape[1] in (4, 9):
        d = int(round(math.sqrt(s.shape[1])))
        s = s.reshape(n, d, d)
    require(s.ndim == 3 and s.shape[0] == n and s.shape[1] == s.shape[2] and s.shape[1] in (2, 3),
            f"{name} has shape {s.shape}: give (N, dim, dim) tensors for N = {n}")
    out = np.zeros((n, 3, 3))
    d = s.shape[1]
    out[:, :d, :d] = s
    return out.reshape(n, 9)


def _extra(arrays, n, what):
    out = {}
    for name, a in (arrays or {}).items():
        a = np.asarray(a)
        require(a.shape[:1] == (n,), f"{what} array {name!r} has shape {a.shape}: give one value per {what}")
        if a.dtype == bool:
            a = a.astype(np.uint8)
        if a.ndim > 2:
            a = a.reshape(n, -1)
        out[str(name)] = np.ascontiguousarray(a)
    return out


def _write_mesh(path, points, cells, point_data=None, cell_data=None, field_data=None):
    import meshio

    path = Path(path)
    require(path.suffix == ".vtu", f"VTK file {path} does not end in .vtu: name it *.vtu")
    mesh = meshio.Mesh(points, cells, point_data=point_data or {}, cell_data=cell_data or {},
                       field_data=field_data or {})
    with atomic_path(path) as tmp:
        meshio.write(tmp, mesh, file_format="vtu")
    return path


def write_particles(path, centers, radii, *, velocity=None, force=None, stress=None, material=None,
                    extra: dict | None = None):
    """Grains as vertices of a ``.vtu`` with per-grain arrays. Returns the path."""
    c = np.asarray(centers, dtype=float)
    require(c.ndim == 2 and c.shape[1] in (2, 3), f"centers have shape {c.shape}: give (N, 2) or (N, 3)")
    n = c.shape[0]
    r = np.asarray(radii, dtype=float).ravel()
    require(r.size == n, f"{r.size} radii for {n} centres: give one radius per grain")
    pd = {"radius": r, "diameter": 2 * r}
    if velocity is not None:
        pd["velocity"] = _pad3(velocity, n, "velocity")
    if force is not None:
        pd["force"] = _pad3(force, n, "force")
    if stress is not None:
        pd["stress"] = _tensor9(stress, n)
    if material is not None:
        m = np.asarray(material).ravel()
        require(m.size == n, f"{m.size} material ids for {n} grains: give one per grain")
        pd["material"] = m.astype(np.int32)
    pd.update(_extra(extra, n, "particle"))
    cells = [("vertex", np.arange(n, dtype=np.int64).reshape(-1, 1))] if n else []
    return _write_mesh(path, _pad3(c, n, "centers"), cells, point_data=pd)


def write_contacts(path, centers, pairs, *, normal_force=None, overlap=None, extra: dict | None = None):
    """Contacts as line cells between grain centres (``pairs`` (C, 2)) with per-contact arrays."""
    c = np.asarray(centers, dtype=float)
    require(c.ndim == 2 and c.shape[1] in (2, 3), f"centers have shape {c.shape}: give (N, 2) or (N, 3)")
    p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    nc = p.shape[0]
    if nc:
        require(p.min() >= 0 and p.max() < c.shape[0],
                f"contact pair index outside 0..{c.shape[0] - 1}: give pairs of particle indices")
    cd = {}
    if normal_force is not None:
        nf = np.asarray(normal_force, dtype=float)
        cd["normal_force"] = nf.ravel() if nf.ndim == 1 else _pad3(nf, nc, "normal_force")
    if overlap is not None:
        o = np.asarray(overlap, dtype=float).ravel()
        require(o.size == nc, f"{o.size} overlaps for {nc} contacts: give one per contact")
        cd["overlap"] = o
    cd.update(_extra(extra, nc, "contact"))
    for k, v in cd.items():
        require(v.shape[0] == nc, f"contact array {k!r} has {v.shape[0]} values for {nc} contacts: give one per contact")
    cells = [("line", p)] if nc else []
    cell_data = {k: [v] for k, v in cd.items()} if nc else {}
    return _write_mesh(path, _pad3(c, c.shape[0], "centers"), cells, cell_data=cell_data)


def box_outline(lo, hi):
    """Points (P, 3) and line cells (L, 2) of an axis-aligned box (2-D rectangle or 3-D box)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if lo.size == 2:
        pts = np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0], [lo[0], hi[1], 0]])
        return pts, np.array([[0, 1], [1, 2], [2, 3], [3, 0]])
    pts = np.array([[x, y, z] for z in (lo[2], hi[2]) for y in (lo[1], hi[1]) for x in (lo[0], hi[0])])
    lines = [[0, 1], [2, 3], [0, 2], [1, 3], [4, 5], [6, 7], [4, 6], [5, 7], [0, 4], [1, 5], [2, 6], [3, 7]]
    return pts, np.array(lines)


def cylinder_outline(center_xy, radius, zlo, zhi, segments: int = 64):
    """Points and line cells of a cylinder: top and bottom rims plus four generators."""
    t = np.linspace(0, 2 * math.pi, segments, endpoint=False)
    ring = np.c_[center_xy[0] + radius * np.cos(t), center_xy[1] + radius * np.sin(t)]
    pts = np.vstack([np.c_[ring, np.full(segments, zlo)], np.c_[ring, np.full(segments, zhi)]])
    k = np.arange(segments)
    lines = [np.c_[k, (k + 1) % segments], np.c_[k + segments, (k + 1) % segments + segments]]
    g = np.arange(0, segments, max(1, segments // 4))
    lines.append(np.c_[g, g + segments])
    return pts, np.vstack(lines)


def write_walls(path, lo, hi, *, shape: str = "box", cylinder_radius: float | None = None, center_xy=None):
    """The sample boundary as line cells: a box outline, or a cylinder about ``center_xy``."""
    if shape == "cylinder":
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        require(lo.size == 3 and cylinder_radius, "cylinder walls need 3-D lo/hi and cylinder_radius: give them")
        cxy = center_xy if center_xy is not None else 0.5 * (lo[:2] + hi[:2])
        pts, lines = cylinder_outline(cxy, cylinder_radius, lo[2], hi[2])
    else:
        pts, lines = box_outline(lo, hi)
    return _write_mesh(path, pts, [("line", lines.astype(np.int64))])


class PVDSeries:
    """A ParaView ``.pvd`` collection: ``add(time, file)`` appends and rewrites it atomically.

    Files are listed relative to the ``.pvd``'s folder. ``part`` distinguishes several
    datasets per time (e.g. 0 particles, 1 contacts, 2 walls). An existing ``.pvd`` is
    read back on construction with ``resume=True`` so a restarted run keeps its history.
    """

    def __init__(self, path, *, resume: bool = False):
        self.path = Path(path)
        require(self.path.suffix == ".pvd", f"collection {self.path} does not end in .pvd: name it *.pvd")
        self.entries: list[tuple[float, int, str]] = []
        if resume and self.path.exists():
            self.entries = self._read(self.path)

    @staticmethod
    def _read(path):
        root = ET.parse(path).getroot()
        return [(float(d.get("timestep")), int(d.get("part", 0)), d.get("file"))
                for d in root.iter("DataSet")]

    def add(self, time: float, file, part: int = 0) -> None:
        """Register ``file`` at ``time`` and rewrite the collection."""
        require(math.isfinite(float(time)), f"time {time!r} is not finite: give a number of seconds")
        f = Path(file)
        try:
            rel = os.path.relpath(f.resolve(), self.path.parent.resolve())
        except ValueError:  # different drive (Windows)
            rel = str(f.resolve())
        self.entries.append((float(time), int(part), Path(rel).as_posix()))
        self.write()

    def write(self) -> None:
        rows = "\n".join(f'    <DataSet timestep="{t:.17g}" group="" part="{p}" file={quoteattr(f)}/>'
                         for t, p, f in self.entries)
        text = ('<?xml version="1.0"?>\n'
                '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
                '  <Collection>\n' + rows + ("\n" if rows else "") +
                '  </Collection>\n</VTKFile>\n')
        write_text(self.path, text)

    def __len__(self):
        return len(self.entries)


__all__ = ["write_particles", "write_contacts", "write_walls", "box_outline", "cylinder_outline", "PVDSeries"]
