"""A live run's commands: the operator's (start, pause, step, stop, reset, speed) and the
edits (agents, links, density, partition, law, the map frame), each run on the run's worker
between steps (:meth:`LiveRun.submit`). An edit builds complete new parameters (the pure
functions of ``_edits.py``, which a replay re-applies too), which
replace the old ones only once the engine accepts them, so a run is never left half-edited;
each is recorded as an event and publishes the state re-observed."""

from __future__ import annotations

import math
import time
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from covcon import sim

from .._vocab import LIVE_STATUSES
from . import _edits as E
from ._errors import Conflict, FieldError, NotFound

if TYPE_CHECKING:
    from ._live import LiveRun

__all__ = ["Stepping", "apply", "refresh", "refresh_snapshot", "cmd_start", "cmd_pause",
           "cmd_stop", "cmd_step", "cmd_reset", "cmd_speed", "cmd_agent", "cmd_frame",
           "cmd_mode", "cmd_link", "cmd_density", "cmd_partition", "cmd_controller",
           "step_chunk", "end_stepping"]


@dataclass
class Stepping:
    """What is left of a POST /step request; ``done`` gets the steps taken."""

    left: int
    taken: int = 0
    done: Future = field(default_factory=Future)


def apply(run: LiveRun, params: sim.Params, source: str, kind: str, body: dict) -> str:
    """Swap in edited params (on the worker) only once the engine accepts them, then
    record the edit and publish the re-observed state."""
    try:
        run._edit(params)
    except ValueError as exc:
        raise FieldError(["body"], f"the engine rejects this edit: {exc}") from None
    return run.refresh(source, kind, body)


def refresh(run: LiveRun, source: str, kind: str, body: dict) -> str:
    """Record an edit and publish the state as now observed (its JSON text)."""
    run._event(source, kind, body)
    return run.refresh_snapshot()


def refresh_snapshot(run: LiveRun) -> str:
    """Publish the state as now observed; returns its JSON text (an edit's reply)."""
    run._publish(run._snapshot(run.obs))
    return run.snapshot_text()[1]

# --- operator commands ------------------------------------------------------------------
def cmd_start(run: LiveRun, source: str = "rest") -> None:
    if run.status not in ("created", "paused"):
        raise Conflict(f"cannot start a run that is {run.status}")
    run.flush_pending()  # (what a full disk held back: stored first, or 507)
    run._end_stepping()
    run._restart_pace()
    run.last_step_mono = time.monotonic()
    run._set_status("running")
    run._event(source, "start", {})


def cmd_pause(run: LiveRun, source: str = "rest") -> None:
    """Pause a running run, or end the steps a POST /step still has to take."""
    if run.status == "paused" and run._stepping is not None:
        run._event(source, "pause", {"steps_left": run._stepping.left})
        run._end_stepping()
        run.refresh_snapshot()
        return
    if run.status != "running":
        raise Conflict(f"cannot pause a run that is {run.status}")
    run._set_status("paused")
    run._event(source, "pause", {})


def cmd_stop(run: LiveRun, source: str = "rest") -> None:
    if run.status not in LIVE_STATUSES:
        raise Conflict(f"cannot stop a run that is {run.status}")
    run.flush_pending()
    run._end_stepping()
    run._set_status("stopped")
    run._event(source, "stop", {})


def cmd_step(run: LiveRun, steps: int, source: str = "rest") -> Future:
    """Take ``steps`` steps from a created or paused run, in chunks between which
    commands are served (a pause ends them). Returns a future of the steps taken."""
    if not (isinstance(steps, int) and steps >= 1):
        raise FieldError(["body", "steps"], "steps must be an integer >= 1")
    if run.status not in ("created", "paused"):
        raise Conflict(f"step needs a paused run; this one is {run.status}")
    if run._stepping is not None:
        raise Conflict(f"the run is still taking {run._stepping.left} steps of an "
                       f"earlier request; pause to end them")
    run.flush_pending()
    if run.status == "created":
        run._set_status("paused")
    run._event(source, "step", {"steps": steps})
    run._stepping = Stepping(left=steps)
    return run._stepping.done


def cmd_reset(run: LiveRun, source: str = "rest") -> None:
    if run.status == "running":
        raise Conflict("pause or stop the run before resetting it")
    run.flush_pending()
    run._end_stepping()
    run.epoch += 1
    run._build()
    run.store.update_run(run.id, epoch=run.epoch, t=0.0, steps=0)
    run._store_initial()
    run._set_status("paused")
    run.refresh(source, "reset", {"epoch": run.epoch})
    run._restart_worker()


def cmd_speed(run: LiveRun, speed: float | str, source: str = "rest") -> None:
    """Change the run's pace: simulated seconds per wall second, or "max"."""
    if speed != "max" and (isinstance(speed, bool) or not isinstance(speed, int | float)
                            or not (math.isfinite(speed) and 0 < speed <= 1000)):
        raise FieldError(["body", "speed"], "speed must be in (0, 1000] or \"max\"")
    run.speed = speed if speed == "max" else float(speed)
    run.record["speed"] = run.speed
    run.store.update_run(run.id, speed=str(run.speed))
    run._restart_pace()
    run._publish(run.state_out.model_copy(update=run._pace_fields()))
    run._event(source, "speed", {"speed": run.speed})


def _require_live(run: LiveRun) -> None:
    if run.status not in LIVE_STATUSES:
        raise Conflict(f"the run is {run.status}; edits need a live run")


def cmd_agent(run: LiveRun, agent_id: str, patch: dict, source: str = "rest") -> str:
    run._require_live()
    if agent_id not in run.params.index:
        raise NotFound(f"unknown agent {agent_id!r}")
    params = E.agent_params(run.params, agent_id, patch)  # (a ROS 2 link: external)
    ros2 = dict(run.ros2)
    if patch.get("ros2") is not None:
        link = ros2[agent_id] = sim.Ros2LinkSpec.model_validate(patch["ros2"])
        other = next((k for k, v in ros2.items() if k != agent_id
                      and v.vehicle == link.vehicle), None)
        if other is not None:
            raise FieldError(["body", "ros2", "namespace"], f"agent {other!r} already "
                             f"links to this vehicle ({link.dialect} {link.namespace})")
    simulated = patch.get("source") is not None and patch["source"] != "external"
    if patch.get("clear_ros2") or simulated:
        ros2.pop(agent_id, None)
    if simulated:
        run.poses.pop(agent_id, None)
    body = {"agent": agent_id, **{k: v for k, v in patch.items() if k != "clear_ros2"
                                  or v}}
    old, run.ros2 = run.ros2, ros2
    try:
        return run.apply(params, source, "agent", body)
    except Exception:
        run.ros2 = old
        raise


def cmd_frame(run: LiveRun, frame: dict, source: str = "rest") -> str:
    """Move the field in the lab's map frame (the ROS 2 links' transform)."""
    run._require_live()
    run.frame = sim.FrameSpec.model_validate(frame)
    return run.refresh(source, "frame", frame)


def cmd_mode(run: LiveRun, agent_id: str, mode: str, source: str = "rest") -> str:
    """Hold an agent or resume it (mode ``hold`` or ``track``), a quick command (submit it
    with ``quick=True``): while the run runs, the server answers at once with the mode
    asked (a hold also holds the vehicle: its next cmds hold), and the engine's edit
    follows the step in flight (if any), queued behind the commands before it, which
    records the event where the engine applied it: the step it would have been applied at
    had the command waited. (A mode edit of a known agent cannot be refused.) A paused
    run's engine is idle: the edit is made before the answer."""
    run._require_live()
    if agent_id not in run.params.index:
        raise NotFound(f"unknown agent {agent_id!r}")
    if run._engine().pending or run.status == "running":
        run._mode_mark(agent_id, mode)
        run.commands.post(lambda: _mode_in_engine(run, agent_id, mode, source))
        return run.refresh_snapshot()
    return run.apply(run.params.with_agent(agent_id, mode=mode), source, mode,
                     {"agent": agent_id})


def _mode_in_engine(run: LiveRun, agent_id: str, mode: str, source: str) -> None:
    """The engine's side of a mode answered mid-step (on the worker, after the step)."""
    try:
        if (run.status in LIVE_STATUSES and run.engine is not None
                and agent_id in run.params.index):
            run.apply(run.params.with_agent(agent_id, mode=mode), source, mode,
                      {"agent": agent_id})
    finally:
        run._mode_mark(agent_id, None)


def cmd_link(run: LiveRun, src: str, dst: str, delay: float | None,
             source: str = "rest") -> str:
    run._require_live()
    for end in (src, dst):
        if end not in run.params.index:
            raise NotFound(f"unknown agent {end!r}")
    if src == dst:
        raise FieldError(["path"], "a link joins two different agents")
    return run.apply(E.link_params(run.params, src, dst, delay), source, "link",
                      {"source": src, "target": dst, "delay": delay})


def cmd_density(run: LiveRun, peaks: list[dict], source: str = "rest") -> str:
    run._require_live()
    if run.is_mission:
        raise Conflict("a search mission's priority comes from its probability maps; "
                       "it has no peaks to edit")
    return run.apply(E.density_params(run.params, peaks), source, "density",
                      {"peaks": peaks})


def _normalisation(run: LiveRun) -> str:
    return E.normalisation(run.params)


def cmd_partition(run: LiveRun, body: dict, source: str = "rest") -> str:
    run._require_live()
    return run.apply(E.partition_params(run.params, body), source, "partition", body)


def cmd_controller(run: LiveRun, law: str, source: str = "rest") -> str:
    """Switch the coverage law ("source" or "normalised", :data:`sim.LAW_KINDS`)."""
    run._require_live()
    return run.apply(E.controller_params(run.params, law), source, "controller",
                      {"law": law})


# --- steps on request (POST /step), taken by the worker ---------------------------------
def step_chunk(run: LiveRun) -> None:
    """The next chunk of a POST /step request's steps (commands are served between)."""
    st = run._stepping
    assert st is not None
    batch = run._batch(paced=False, limit=st.left)
    st.left -= len(batch)
    st.taken += len(batch)
    last = st.left <= 0 or batch[-1].done or run.status not in LIVE_STATUSES
    if last:
        run._stepping = None  # the state published with the last chunk: none to go
    try:
        run._commit(batch)  # (stored before the request hears it is done)
    finally:
        if last and not st.done.done():
            st.done.set_result(st.taken)


def end_stepping(run: LiveRun) -> None:
    """End a POST /step request (its reply gets the steps taken so far)."""
    st, run._stepping = run._stepping, None
    if st is not None and not st.done.done():
        st.done.set_result(st.taken)
