"""Words for what the scene and the panel show of an agent's link."""

from __future__ import annotations


def link_tag(a: dict) -> str:
    """A short badge of an agent's link for the scene: ``ROS2 twist 0.1s``, ``ZENOH 0.1s``
    (the newest pose's age), nothing for a simulated agent."""
    ln = a.get("link") or {"kind": "zenoh" if a.get("source") == "external" else "simulated"}
    if ln["kind"] == "simulated":
        return ""
    tag = f"ROS2 {ln.get('profile')}" if ln["kind"] == "ros2" else "ZENOH"
    age = ln.get("age")
    return f"{tag} {'-' if age is None else f'{age:.1f}s'}"


def link_text(a: dict) -> str:
    """The selected agent's link, for the panel (markdown)."""
    ln = a.get("link") or {"kind": "zenoh" if a.get("source") == "external" else "simulated"}
    if ln["kind"] == "simulated":
        return "link: simulated"
    head = (f"link: ROS 2 {ln.get('dialect')} `{ln.get('namespace')}` ({ln.get('profile')})"
            if ln["kind"] == "ros2" else "link: CovCon Zenoh")
    age = ln.get("age")
    lines = [head, f"pose `{ln.get('pose_topic') or '-'}`, age "
             f"{'-' if age is None else f'{age:.2f} s'}",
             f"commands `{', '.join(ln.get('cmd_topics') or []) or '-'}`",
             f"rx {ln.get('accepted', 0)} / tx {ln.get('sent', 0)} / rejected "
             f"{ln.get('rejected', 0)}"]
    return "  \n".join(lines)
