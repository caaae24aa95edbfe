"""Perturbed reruns of the tests that integrate a DEM or compaction trajectory.

A DEM path is chaotic: the last bit of any input changes it, so a test that holds for one path and
not for its neighbours tests the machine, not the model. Such a test is marked
``@pytest.mark.trajectory`` and takes the ``perturbation`` fixture, through which it derives its
seed (:meth:`Perturbation.seed`) or a 1e-12 relative jitter of its positions
(:meth:`Perturbation.jitter`, :meth:`Perturbation.pack`). Variant 0 is the unperturbed test.

``pytest --perturb N`` reruns every marked test with the variants 0..N (ids ``p0`` .. ``pN``);
without the option only variant 0 runs, under the test's usual id. ``make test`` runs the suite
with ``--perturb 3``. The tolerances of the marked tests come from the spread measured over such
variants; each test's docstring gives it. A test hands the quantities it asserts on to
:meth:`Perturbation.measure`; ``pytest --perturb N`` prints their spread over the variants at the end
(with ``--perturb-log PATH`` also under xdist); that is how the docstrings' spreads were measured.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
from collections import defaultdict

import numpy as np
import pytest

JITTER = 1e-12        # relative size of the position jitter of a perturbed variant
_MEASURED: dict = defaultdict(dict)   # (test id without the variant, quantity) -> {variant: value}


def pytest_addoption(parser):
    parser.addoption("--perturb", type=int, default=0, metavar="N",
                     help="rerun the tests marked 'trajectory' with N perturbed variants (ids p0..pN; "
                          "p0 is the unperturbed test)")
    parser.addoption("--perturb-log", default=None, metavar="PATH",
                     help="append every quantity a trajectory test measures to PATH (JSON lines; also "
                          "under xdist) and print their spread over the variants at the end")


def pytest_configure(config):
    if config.getoption("perturb") < 0:
        raise pytest.UsageError(f"--perturb {config.getoption('perturb')} is negative: give N >= 0 variants")
    # A shell starts a background job (`make test &`, nohup) with SIGINT ignored, and Python then keeps
    # SIG_IGN instead of installing its KeyboardInterrupt handler; the Ctrl-C tests (test_cli_run,
    # test_sweep) need the handler an interactive run has, here and in the subprocesses they start.
    import signal
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_sessionstart(session):
    """Under xdist (``-n 2``), compile the Numba kernels once before the workers start (tests/warm_numba.py):
    two disjoint halves in parallel, then the rest (2-D and 3-D in parallel); otherwise each worker compiles all of them.
    Skipped when the engine's main kernel is already cached (a warm cache: nothing to gain) and with
    ``CHEMCOMPACT_WARM=0``."""
    import subprocess
    import sys
    import time
    from pathlib import Path

    config = session.config
    if hasattr(config, "workerinput") or not (config.getoption("numprocesses", None) or 0) >= 2 \
            or os.environ.get("CHEMCOMPACT_WARM", "1") == "0":
        return
    root = Path(__file__).resolve().parent.parent
    if any((root / "dem" / "__pycache__").glob("stepping.advance-*.nbi")):
        return
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(root)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    script = str(root / "tests" / "warm_numba.py")
    t0 = time.perf_counter()
    failed, phases = [], []
    for parts in (("engine", "geometry"), ("study2", "study3")):
        tp = time.perf_counter()
        procs = {p: subprocess.Popen([sys.executable, script, p], cwd=root, env=env, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, text=True) for p in parts}
        for p, proc in procs.items():
            try:
                _, err = proc.communicate(timeout=900)
            except subprocess.TimeoutExpired:
                proc.kill()
                err = "timed out"
            if proc.returncode:
                failed.append(f"{p}: {(err or '').strip().splitlines()[-1:] or '?'}")
        phases.append(f"{' || '.join(parts)} {time.perf_counter() - tp:.0f} s")
    tr = config.pluginmanager.get_plugin("terminalreporter")
    if tr is not None:
        tr.write_line(f"numba warm-up (tests/warm_numba.py): {time.perf_counter() - t0:.0f} s ({'; '.join(phases)})"
                      + (f"; failed, the tests compile for themselves: {'; '.join(failed)}" if failed else ""))


def pytest_generate_tests(metafunc):
    if "perturbation" not in metafunc.fixturenames:
        return
    n = metafunc.config.getoption("perturb")
    if n > 0:
        # module scope: module fixtures that run a trajectory once for several tests are rebuilt per variant
        metafunc.parametrize("perturbation", range(n + 1), ids=[f"p{k}" for k in range(n + 1)],
                             indirect=True, scope="module")


def pytest_collection_modifyitems(config, items):
    """A marked test must use the fixture (else its variants are the same run) and vice versa."""
    for item in items:
        marked = item.get_closest_marker("trajectory") is not None
        uses = "perturbation" in getattr(item, "fixturenames", ())
        if marked != uses:
            raise pytest.UsageError(
                f"{item.nodeid}: " + ("marked 'trajectory' but does not use the 'perturbation' fixture"
                                      if marked else "uses the 'perturbation' fixture but is not marked 'trajectory'")
                + ": mark it and route its seed or positions through the fixture")
        if marked and config.pluginmanager.hasplugin("xdist"):
            # --dist loadgroup: one variant of one module on one worker, so a module fixture that
            # runs a trajectory for several tests runs once per variant, not once per worker
            spec = getattr(item, "callspec", None)
            k = spec.params.get("perturbation", 0) if spec is not None else 0
            item.add_marker(pytest.mark.xdist_group(f"{item.nodeid.split('::')[0]}::p{k}"))


@dataclasses.dataclass(frozen=True)
class Perturbation:
    """Variant ``index`` of a trajectory test (0 = unperturbed); everything derives from the index."""

    index: int = 0
    log: str | None = dataclasses.field(default=None, compare=False)

    def seed(self, base: int) -> int:
        """The seed of this variant for a test written with seed ``base`` (variant 0: ``base``)."""
        return int(base) + 1000 * self.index

    def jitter(self, x, scale: float | None = None) -> np.ndarray:
        """A copy of positions ``x`` moved by a uniform random 1e-12 relative jitter (of ``scale``,
        default the largest coordinate magnitude), deterministic in the index; variant 0: unchanged."""
        x = np.array(x, dtype=float, copy=True)
        if self.index == 0 or x.size == 0:
            return x
        L = float(np.abs(x).max()) if scale is None else float(scale)
        rng = np.random.default_rng([self.index, 0x7E12])
        return x + JITTER * L * rng.uniform(-1.0, 1.0, x.shape)

    def pack(self, pk):
        """A :class:`dem.packing.Pack` with jittered centres (variant 0: the pack itself)."""
        return pk if self.index == 0 else dataclasses.replace(pk, centers=self.jitter(pk.centers))


    def measure(self, name: str, value) -> float:
        """Record a quantity the test asserts on (for the spread summary); returns it as a float."""
        value = float(value)
        test = os.environ.get("PYTEST_CURRENT_TEST", "?").split(" ")[0]
        test = re.sub(r"\[p\d+\]|(?<=\[)p\d+-|-p\d+(?=\])", "", test)
        _MEASURED[(test, name)][self.index] = value
        if self.log:
            with open(self.log, "a") as fh:
                fh.write(json.dumps({"test": test, "name": name, "variant": self.index, "value": value}) + "\n")
        return value


def pytest_terminal_summary(terminalreporter, config):
    measured = _MEASURED
    log = config.getoption("perturb_log")
    if log and os.path.exists(log):        # every worker's measurements (xdist)
        measured = defaultdict(dict)
        with open(log) as fh:
            for line in fh:
                m = json.loads(line)
                measured[(m["test"], m["name"])][m["variant"]] = m["value"]
    if not measured or config.getoption("perturb") == 0:
        return
    tr = terminalreporter
    tr.section("spread of the measured quantities over the perturbed variants")
    for (test, name), by in sorted(measured.items()):
        v = np.array([by[k] for k in sorted(by)])
        ref = by.get(0, v[0])
        dev = np.abs(v - ref).max()
        rel = dev / abs(ref) if ref != 0 else float("inf")
        tr.write_line(f"{test} {name}: n={v.size} p0={ref:.6g} min={v.min():.6g} max={v.max():.6g} "
                      f"max|v-p0|={dev:.3g} ({rel:.3g} rel)")


@pytest.fixture(scope="module")
def perturbation(request) -> Perturbation:
    """The variant of a ``trajectory`` test (see the module docstring)."""
    return Perturbation(int(getattr(request, "param", 0)), request.config.getoption("perturb_log"))
