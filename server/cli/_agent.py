"""``covcon agent`` (a virtual vehicle on Zenoh) and ``covcon swarm`` (N of them for a
fleet's external agents, a demo)."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

from .._vocab import AGENT_MODELS
from ._common import positive_float, positive_int


def _agent(args: argparse.Namespace) -> int:
    import signal
    import threading

    import numba

    from ..vehicle import VirtualAgent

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

    from ..bridge import session_config
    from ..vehicle import fetch_scenario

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


def _link_args(p: argparse.ArgumentParser, config_help: str) -> None:
    """The flags agent and swarm share after their own: the link to the console and the pace."""
    p.add_argument("--connect", action="append", metavar="ENDPOINT", default=None,
                   help="console's Zenoh endpoint (default tcp/127.0.0.1:7447)")
    p.add_argument("--zenoh-config", default=None, metavar="FILE",
                   help="the vehicle's Zenoh JSON5 config, e.g. docs/zenoh-vehicle.json5"
                        + config_help)
    p.add_argument("--distributed", action="store_true",
                   help="compute the own cell and control in the vehicle")
    p.add_argument("--rate", type=positive_float, default=20.0, help="pose rate, Hz")
    p.add_argument("--duration", type=positive_float, default=None, help="s, then exit")


def add_parser(sub: argparse._SubParsersAction) -> None:
    agent = sub.add_parser("agent",
                           help="a virtual vehicle on Zenoh (follows cmd, or --distributed)")
    agent.add_argument("--fleet", required=True)
    agent.add_argument("--id", required=True)
    agent.add_argument("--model", choices=AGENT_MODELS, default="single")
    agent.add_argument("--p", type=float, nargs=2, metavar=("X", "Y"), default=None,
                       help="start here (default: the run's position of this agent)")
    _link_args(agent, "")
    agent.set_defaults(func=_agent)

    swarm = sub.add_parser("swarm", help="start N covcon agent processes for a fleet (a demo)")
    swarm.add_argument("--fleet", required=True)
    swarm.add_argument("--count", type=positive_int, required=True)
    swarm.add_argument("--model", choices=AGENT_MODELS, default=None,
                       help="default: each agent's model in the scenario")
    _link_args(swarm, "; {id} in FILE: each agent's id")
    swarm.set_defaults(func=_swarm)
