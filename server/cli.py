"""The ``covcon`` command line.

Bad input gets one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

import numpy as np

from covcon import sim

from ._vocab import AGENT_MODELS


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # argparse's default prints usage; keep one line
        self.exit(2, f"covcon: error: {message}\n")


def _demo(args: argparse.Namespace) -> int:
    """Partition a random team on the default field and print a table of its cells."""
    field = sim.Field.rectangle(0.0, 0.0, 10.0, 10.0)
    density = sim.GaussianMixture(((2.0, 2.0), (8.0, 8.0)), sigma=1.0)
    rng = np.random.default_rng(args.seed)
    p = rng.uniform(0.5, 9.5, size=(args.n, 2))
    kw: dict = {}
    traits = sim.partition_traits(args.kind)
    if traits.weighted:
        kw["weights"] = rng.uniform(0.6, 1.4, size=args.n)
    if traits.guaranteed:
        kw["radii"] = np.full(args.n, args.radius)
    t0 = time.perf_counter()
    cells = sim.partition(p, field, density, kind=args.kind, resolution=args.resolution, **kw)
    ms = (time.perf_counter() - t0) * 1e3
    print(f"{args.kind} partition of {args.n} agents on a 10 m square, two peaks "
          f"(2, 2) and (8, 8), sigma 1 m; method {cells.method}, {ms:.1f} ms")
    print(f"{'agent':>5} {'x':>7} {'y':>7} {'mass':>9} {'Cx':>7} {'Cy':>7} {'|p-C|':>7}")
    err = np.linalg.norm(cells.centroid - cells.positions, axis=1)
    for i in range(cells.n):
        x, y = cells.positions[i]
        cx, cy = cells.centroid[i]
        print(f"{i:>5} {x:7.3f} {y:7.3f} {cells.mass[i]:9.5f} {cx:7.3f} {cy:7.3f} {err[i]:7.3f}")
    print(f"H = {cells.cost():.6f}   neutral mass = {cells.neutral_mass:.6f}   "
          f"total mass = {cells.total_mass:.6f}")
    return 0


class _Progress:
    """A one-line progress bar on a terminal's stderr; silent otherwise."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.on = sys.stderr.isatty()
        self.last = -1

    def __call__(self, done: float, total: float) -> None:
        if not self.on or total <= 0:
            return
        pct = int(100 * min(done / total, 1.0))
        if pct != self.last:
            self.last = pct
            bar = "#" * (pct // 4)
            sys.stderr.write(f"\r{self.label} [{bar:<25}] {pct:3d}%")
            if pct == 100:
                sys.stderr.write("\n")
            sys.stderr.flush()


def _parse_sets(items: Sequence[str]) -> dict:
    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--set {item!r}: expected path=value")
        path, raw = item.split("=", 1)
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw  # a bare string such as --set partition.kind=gv
        out[path.strip()] = value
    return out


def _scenario(args: argparse.Namespace) -> sim.Scenario:
    sc = sim.load_scenario(args.scenario)
    sets = _parse_sets(args.set or [])
    return sc.with_overrides(sets) if sets else sc


def _presets(args: argparse.Namespace) -> int:
    del args
    for name in sim.list_presets():
        sc = sim.load_preset(name)
        models = sorted({a.model for a in sc.agents})
        print(f"{name:<22} {len(sc.agents):>4} agents ({', '.join(models)}), "
              f"{sc.partition.kind}, {sc.controller.kind}, t_final {sc.t_final:g} s  "
              f"{sc.description.splitlines()[0] if sc.description else ''}")
    return 0


def _run(args: argparse.Namespace) -> int:
    from covcon.sim.report import plot_run, write_run

    sc = _scenario(args)
    out = Path(args.out)
    t0 = time.perf_counter()
    res = sim.simulate(sc, seed=args.seed, t_final=args.t_final,
                       progress=_Progress(f"run {sc.name}"))
    wall = time.perf_counter() - t0
    summary = write_run(res, out)
    if args.plot:
        plot_run(res, out)
    print(f"{sc.name} seed {res.seed}: {summary['steps']} steps to t = "
          f"{summary['t_final']:.3g} s in {wall:.2f} s; H {summary['H_initial']:.5g} -> "
          f"{summary['H_final']:.5g}, max |p - C| {summary['max_centroid_error_final']:.3g} m,"
          f" min distance {summary['min_pairwise_distance'] or float('nan'):.3g} m; "
          f"wrote {out}")
    return 0


def _table2(res, count: int, args: argparse.Namespace, out: Path) -> None:
    """Fig. 6.5 / Table 2: every range variant and the no-search baseline on the same seeds
    (``res`` is the ch6-sim sweep just run: the "no limit" row)."""
    from covcon.sim.report import plot_variants, write_json
    from covcon.sim.table2 import TABLE2_VARIANTS, sweep_table2

    text, results = sweep_table2(
        range(count), jobs=args.jobs, t_final=args.t_final, done={"no limit": res},
        cluster=args.cluster,
        progress=lambda label, d, t: _Progress(f"table 2 {label}")(d, t))
    (out / "table2.txt").write_text(text + "\n")
    t = res.t
    with (out / "table2_mean_H.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", *(f"mean_H[{lab}]" for lab in results),
                    *(f"std_H[{lab}]" for lab in results)])
        cols = [np.interp(t, r.t, r.mean_H) for r in results.values()]
        cols += [np.interp(t, r.t, r.std_H) for r in results.values()]
        for k, tk in enumerate(t):
            w.writerow([f"{tk:.6g}", *(f"{c[k]:.10g}" for c in cols)])
    write_json(out / "table2.json", {
        label: {"preset": TABLE2_VARIANTS[label], "seeds": list(r.seeds),
                "H_at_times": [s.get("H_at_times") for s in r.summaries],
                "detected_targets": [s.get("detected_targets") for s in r.summaries]}
        for label, r in results.items()})
    if args.plot:
        plot_variants({lab: (r.t, r.mean_H) for lab, r in results.items()},
                      f"ch6-sim: mean H_exact over {count} seeds", out / "table2_mean_H.png")
    print(text)


def _parse_grid(items: Sequence[str]) -> dict[str, list]:
    """``--grid PATH=V1,V2,...``: the values are JSON (``[V1,V2,...]``; a list value keeps
    its commas), else comma-separated, each JSON or a bare string (``kind=gv,gmw``)."""
    out: dict[str, list] = {}
    for item in items:
        path, sep, raw = item.partition("=")
        path = path.strip()
        if not sep or not path:
            raise ValueError(f"--grid {item!r}: expected PATH=V1,V2,...")
        if path in out:
            raise ValueError(f"--grid {path}: given twice")
        try:
            values = json.loads(f"[{raw}]")
        except json.JSONDecodeError:
            values = []
            for v in raw.split(","):
                try:
                    values.append(json.loads(v))
                except json.JSONDecodeError:
                    values.append(v.strip())
        if not values:
            raise ValueError(f"--grid {path}: no values")
        out[path] = values
    return out


def _duration(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = round(s)
    return (f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else
            f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s")


class _SweepProgress:
    """``label [####    ] done/total runs, F failed, ETA 1m05s`` on a terminal's stderr
    (silent otherwise); the ETA from this session's pace."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.on = sys.stderr.isatty()
        self.t0 = time.monotonic()
        self.failed = 0

    def line(self, done: int, total: int) -> str:
        rate = done / max(time.monotonic() - self.t0, 1e-9)
        eta = (total - done) / rate if done else math.inf
        bar = "#" * (25 * done // max(total, 1))
        failed = f", {self.failed} failed" if self.failed else ""
        return f"{self.label} [{bar:<25}] {done}/{total} runs{failed}, ETA {_duration(eta)}"

    def __call__(self, done: int, total: int) -> None:
        if self.on:
            end = "\n" if done >= total else ""
            sys.stderr.write(f"\r{self.line(done, total):<79}{end}")
            sys.stderr.flush()


def _journal(path: Path) -> list[sim.RunRecord]:
    """The runs recorded in ``runs.jsonl`` (a line cut short by a kill is skipped)."""
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(sim.RunRecord.from_json(json.loads(line)))
        except (ValueError, KeyError, TypeError):
            continue
    return out


def _sweep(args: argparse.Namespace) -> int:
    from covcon.sim.report import plot_grid_sweep, write_grid_sweep, write_json

    sc = _scenario(args)
    grid = _parse_grid(args.grid or [])
    count = args.seeds if args.seeds is not None else (sc.monte_carlo or 10)
    points = sim.expand_grid(sc, grid)  # a bad path or value: one line before any run
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    journal = out / "runs.jsonl"
    done = _journal(journal)
    bar = _SweepProgress(f"sweep {sc.name}")
    with journal.open("a") as fh:
        if fh.tell() and not journal.read_bytes().endswith(b"\n"):
            fh.write("\n")  # after a line cut short: start a new one

        def on_run(rec: sim.RunRecord) -> None:
            fh.write(json.dumps(rec.to_json()) + "\n")
            fh.flush()  # a killed sweep keeps every run that had ended
            bar.failed += not rec.ok

        t0 = time.perf_counter()
        try:
            res = sim.grid_sweep(sc, grid, range(count), jobs=args.jobs, cluster=args.cluster,
                                 t_final=args.t_final, done=done, on_run=on_run,
                                 progress=bar)
        except ImportError as exc:  # --cluster without dask: name the extra
            raise ValueError(str(exc)) from None
        wall = time.perf_counter() - t0
    stats = write_grid_sweep(res, out)
    ok = [r.summary for r in res.runs if r.summary is not None]
    h0 = np.array([s["H_initial"] for s in ok])
    h1 = np.array([s["H_final"] for s in ok])
    write_json(out / "sweep.json", {
        "preset": sc.name, "grid": grid, "seeds": list(res.seeds), "points": len(points),
        "runs": len(res.runs), "resumed": res.resumed, "failed": len(res.failed),
        "cluster": args.cluster, "wall_s": wall,
        "H_initial_mean": float(h0.mean()) if ok else None,
        "H_final_mean": float(h1.mean()) if ok else None,
        "H_final_std": float(h1.std()) if ok else None})
    if args.plot:
        plot_grid_sweep(res, out)
    resumed = f", {res.resumed} already in {out}" if res.resumed else ""
    print(f"{sc.name}: {len(points)} grid point{'s' * (len(points) > 1)} x {count} seeds = "
          f"{len(res.runs)} runs{resumed} in {wall:.1f} s"
          + (f"; mean H {h0.mean():.5g} -> {h1.mean():.5g} (std {h1.std():.3g})" if ok else "")
          + f"; wrote {out}")
    if grid and len(stats) <= 50:
        for s in stats:
            mean, std = s.metrics.get("H_final", (math.nan, math.nan))
            vals = ", ".join(f"{k}={json.dumps(v)}" for k, v in s.values.items())
            print(f"  {vals}: H_final {mean:.5g} +- {std:.3g} ({s.runs} runs"
                  + (f", {s.failed} failed)" if s.failed else ")"))
    if res.failed:
        first = res.failed[0]
        print(f"covcon: {len(res.failed)} of {len(res.runs)} runs failed (the error column "
              f"of summaries.csv; re-run to retry them); first: point {first.point} seed "
              f"{first.seed}: {first.error}", file=sys.stderr)
        return 1
    if args.scenario == "ch6-sim" and not args.set and not grid:
        _table2(res.seed_result(), count, args, out)
    return 0


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from ._settings import Settings
    from .api import create_app
    from .store import DbLock

    overrides = {k: v for k, v in {
        "host": args.host, "port": args.port, "db": args.db, "viser_port": args.viser_port,
        "zenoh_listen": args.zenoh_listen, "zenoh_config": args.zenoh_config,
        "hold_timeout": args.hold_timeout, "default_preset": args.preset,
        "max_sweeps": args.max_sweeps, "sweep_cluster": args.sweep_cluster}.items()
        if v is not None}
    if args.no_viser:
        overrides["viser"] = False
    if args.no_zenoh:
        overrides["zenoh"] = False
    if args.no_default_run:
        overrides["default_preset"] = None
    try:
        settings = Settings(**overrides)
    except Exception as exc:  # pydantic's message names the setting
        raise ValueError(str(exc).replace("\n", " ")) from None
    if settings.default_preset and settings.default_preset not in sim.list_presets():
        raise ValueError(f"--preset {settings.default_preset}: unknown preset")
    if settings.zenoh:  # the bridge checks it too; here it is one line, not a traceback
        from .bridge import require_secure, session_config

        require_secure(session_config(listen=[settings.zenoh_listen],
                                      config_file=settings.zenoh_config))
    app = create_app(settings)
    # Taken here, not only in the app's lifespan, so a second server on the database gets
    # one line and exit code 2 (DatabaseInUse is an OSError) instead of uvicorn's traceback.
    lock = DbLock(settings.db).acquire()
    app.state.db_lock = lock  # the lifespan uses it instead of taking its own
    try:
        print(f"CovCon console: http://{settings.host}:{settings.port}/   (API docs at "
              f"/docs, database {settings.db})", flush=True)
        uvicorn.run(app, host=settings.host, port=settings.port, workers=1,
                    log_level="warning")
    finally:
        lock.release()
    return 0


def _agent(args: argparse.Namespace) -> int:
    import signal
    import threading

    import numba

    from .vehicle import VirtualAgent

    numba.set_num_threads(1)  # one vehicle, one core: a swarm must not oversubscribe
    agent = VirtualAgent(args.fleet, args.id, args.model, connect=args.connect,
                         distributed=args.distributed, rate=args.rate,
                         p0=tuple(args.p) if args.p else None, config_file=args.zenoh_config)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    print(f"covcon agent {args.id} ({args.model}{', distributed' if args.distributed else ''})"
          f" on covcon/{args.fleet}", flush=True)
    try:
        agent.run(stop, duration=args.duration)
    finally:
        # closing a session can stall on a peer that is going away too (a swarm stopping):
        # give it 2 s, then leave; the console sees the liveliness token go either way
        closer = threading.Thread(target=agent.close, daemon=True)
        closer.start()
        closer.join(2.0)
        if closer.is_alive():
            sys.stdout.flush()
            os._exit(0)
    return 0


def _swarm(args: argparse.Namespace) -> int:
    """N ``covcon agent`` processes for the fleet's external agents (a demo). ``{id}`` in
    ``--zenoh-config`` stands for each agent's id (its own credentials)."""
    import glob
    import signal
    import subprocess

    import zenoh

    from .bridge import session_config
    from .vehicle import fetch_scenario

    config = args.zenoh_config
    if config and "{id}" in config:  # one identity per vehicle: ask as the first one found
        found = sorted(glob.glob("*".join(glob.escape(s) for s in config.split("{id}"))))
        if not found:
            raise ValueError(f"--zenoh-config {config}: no file matches")
        config = found[0]
    session = zenoh.open(session_config(connect=args.connect or ["tcp/127.0.0.1:7447"],
                                        config_file=config, mode="client"))
    try:
        reply = fetch_scenario(session, args.fleet)
    finally:
        session.close()
    if reply is None:
        raise ValueError(f"no console answers covcon/{args.fleet}/scenario")
    specs = reply["scenario"]["agents"]
    external = [(i, s) for i, s in zip(reply["ids"], specs, strict=False)
                if s.get("source") == "external"]
    if len(external) < args.count:
        raise ValueError(f"the run of fleet {args.fleet!r} has {len(external)} external "
                         f"agents; --count {args.count} needs as many")
    procs = []
    for aid, spec in external[:args.count]:
        model = args.model or spec.get("model", "single")
        if model not in AGENT_MODELS:
            raise ValueError(f"agent {aid} is a {model}; pass --model")
        cmd = [sys.executable, "-m", "covcon", "agent", "--fleet", args.fleet, "--id", aid,
               "--model", model, "--rate", str(args.rate)]
        for ep in args.connect or []:
            cmd += ["--connect", ep]
        if args.zenoh_config:
            cmd += ["--zenoh-config", args.zenoh_config.replace("{id}", aid)]
        if args.distributed:
            cmd.append("--distributed")
        if args.duration:
            cmd += ["--duration", str(args.duration)]
        procs.append(subprocess.Popen(cmd, env={**os.environ, "NUMBA_NUM_THREADS": "1"}))
    print(f"covcon swarm: {len(procs)} agents on covcon/{args.fleet}", flush=True)
    stopping = False  # (bound before the handler is installed: a SIGTERM is never lost)

    def stop(*_: object) -> None:
        nonlocal stopping
        stopping = True
        for p in procs:
            if p.poll() is None:
                p.terminate()
    signal.signal(signal.SIGTERM, stop)
    deadline = [math.inf]

    def reap() -> list[int]:
        while any(p.poll() is None for p in procs):
            if stopping and deadline[0] == math.inf:
                deadline[0] = time.monotonic() + 5.0
            if time.monotonic() > deadline[0]:  # a vehicle that does not stop: kill it
                for p in procs:
                    if p.poll() is None:
                        p.kill()
            time.sleep(0.1)
        return [p.returncode for p in procs]

    try:
        codes = reap()
    except KeyboardInterrupt:
        stopping = True
        stop()
        codes = reap()
    return max(codes, default=0) if all(c >= 0 for c in codes) else 0


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {v}")
    return v


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text}")
    return v


def _cluster(text: str) -> str:
    if text != "local" and "://" not in text:
        raise argparse.ArgumentTypeError(f"expected 'local' or a scheduler address such as "
                                         f"tcp://HOST:8786, got {text!r}")
    return text


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="covcon", description="CovCon cooperative coverage mission console")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    demo = sub.add_parser("partition-demo", help="partition a random team and print its cells")
    demo.add_argument("--n", type=_positive_int, default=10, help="number of agents")
    demo.add_argument("--kind", choices=sim.PARTITION_KINDS, default="voronoi")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--radius", type=float, default=0.2,
                      help="uncertainty radius for gv / gmw, m")
    demo.add_argument("--resolution", type=_positive_int, default=None,
                      help="raster pixels along the longer side (default: exact where possible)")
    demo.set_defaults(func=_demo)

    srv = sub.add_parser("serve", help="start the mission console server")
    srv.add_argument("--host", default=None, help="default 127.0.0.1 (others need "
                     "COVCON_TOKEN)")
    srv.add_argument("--port", type=int, default=None, help="default 8000")
    srv.add_argument("--db", default=None, help="SQLite file (default ./covcon.sqlite)")
    srv.add_argument("--preset", default=None, help="run created at start (default demo)")
    srv.add_argument("--no-default-run", action="store_true")
    srv.add_argument("--no-viser", action="store_true", help="no 3D view")
    srv.add_argument("--no-zenoh", action="store_true", help="no Zenoh bridge")
    srv.add_argument("--zenoh-listen", default=None, metavar="ENDPOINT",
                     help="default tcp/127.0.0.1:7447 (beyond loopback: --zenoh-config with "
                          "authentication and access control)")
    srv.add_argument("--zenoh-config", default=None, metavar="FILE",
                     help="Zenoh JSON5 config, e.g. docs/zenoh-lab.json5")
    srv.add_argument("--viser-port", type=int, default=None, metavar="N", help="default 8080")
    srv.add_argument("--hold-timeout", type=_positive_float, default=None, metavar="S",
                     help="hold an external agent after this long without a fresh pose "
                          "(default 2 s, COVCON_HOLD_TIMEOUT)")
    srv.add_argument("--max-sweeps", type=_positive_int, default=None, metavar="N",
                     help="sweeps run at once, more are queued (default 1, "
                          "COVCON_MAX_SWEEPS)")
    srv.add_argument("--sweep-cluster", type=_cluster, default=None,
                     metavar="local|tcp://HOST:8786",
                     help="run REST sweeps on a Dask cluster (default: a process pool, "
                          "COVCON_SWEEP_CLUSTER)")
    srv.set_defaults(func=_serve)

    for name, text in (("agent", "a virtual vehicle on Zenoh (follows cmd, or --distributed)"),
                       ("swarm", "start N covcon agent processes for a fleet (a demo)")):
        p = sub.add_parser(name, help=text)
        p.add_argument("--fleet", required=True)
        if name == "agent":
            p.add_argument("--id", required=True)
            p.add_argument("--model", choices=AGENT_MODELS, default="single")
            p.add_argument("--p", type=float, nargs=2, metavar=("X", "Y"), default=None,
                           help="start here (default: the run's position of this agent)")
        else:
            p.add_argument("--count", type=_positive_int, required=True)
            p.add_argument("--model", choices=AGENT_MODELS, default=None,
                           help="default: each agent's model in the scenario")
        p.add_argument("--connect", action="append", metavar="ENDPOINT", default=None,
                       help="console's Zenoh endpoint (default tcp/127.0.0.1:7447)")
        p.add_argument("--zenoh-config", default=None, metavar="FILE",
                       help="the vehicle's Zenoh JSON5 config, e.g. docs/zenoh-vehicle.json5"
                            + ("" if name == "agent" else "; {id} in FILE: each agent's id"))
        p.add_argument("--distributed", action="store_true",
                       help="compute the own cell and control in the vehicle")
        p.add_argument("--rate", type=_positive_float, default=20.0, help="pose rate, Hz")
        p.add_argument("--duration", type=_positive_float, default=None, help="s, then exit")
        p.set_defaults(func=_agent if name == "agent" else _swarm)

    pre = sub.add_parser("presets", help="list the built-in scenarios")
    pre.set_defaults(func=_presets)

    for name, func, text in (("run", _run, "run a preset or scenario file headless"),
                             ("sweep", _sweep, "run a preset over a grid of values x many "
                              "seeds, in parallel (resumable)")):
        p = sub.add_parser(name, help=text)
        p.add_argument("scenario", metavar="PRESET_OR_FILE",
                       help="a preset name (covcon presets) or a JSON / YAML scenario file")
        p.add_argument("--t-final", type=_positive_float, default=None, help="s")
        p.add_argument("--set", action="append", metavar="PATH=VALUE",
                       help="override a scenario field, e.g. --set partition.kind=gv "
                            "--set agents.0.health=0.5 (values are JSON)")
        p.add_argument("--out", required=True, help="output directory")
        p.add_argument("--plot", action="store_true", help="also write PNG figures")
        p.set_defaults(func=func)
        if name == "run":
            p.add_argument("--seed", type=int, default=None)
        else:
            p.add_argument("--seeds", type=_positive_int, default=None,
                           help="number of seeds 0..K-1 (default: the preset's monte_carlo)")
            p.add_argument("--grid", action="append", metavar="PATH=V1,V2,...",
                           help="run every combination of these values (JSON, paths as "
                                "--set), e.g. --grid agents.0.health=0.25,0.5,1")
            p.add_argument("--jobs", type=_positive_int, default=None,
                           help="worker processes of the pool or of --cluster local "
                                "(default: all cores)")
            p.add_argument("--cluster", type=_cluster, default=None,
                           metavar="local|tcp://HOST:8786",
                           help="run on a Dask cluster: 'local' starts one on this machine, "
                                "an address submits to a running scheduler (pip install "
                                "covcon[cluster])")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = _build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, TypeError, KeyError, OSError) as exc:
        print(f"covcon: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # zenoh.ZError (no console at --connect, bad config) and kin
        if type(exc).__module__.split(".")[0] != "zenoh":
            raise
        msg = str(exc).split("  at ")[0].strip()  # drop the Rust source location
        print(f"covcon: error: zenoh: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("covcon: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
