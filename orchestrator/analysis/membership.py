"""Who was in an emulated run, and when: every robot's joins and leaves from its log.

Read from the ``/fault`` records (``join``, ``leave``, ``crash``), so a torn log
has its timeline too; the ``robots`` metadata record written at the end of a run
holds the same timeline with each robot's host and address. Pure: no Zenoh.
"""

from __future__ import annotations

from swarm.orchestrator.analysis.runlog import RunLog

EVENTS = {"join": "join", "leave": "leave", "crash": "leave"}


def timeline(run: RunLog) -> dict[int, list[dict]]:
    """Each robot's joins and leaves in order: ``event``, ``tick``, and for a join its
    ``host``, ``address`` and ``rejoin``/``restart``, for a leave its ``reason``."""
    out: dict[int, list[dict]] = {}
    for fault in run.faults:
        event = EVENTS.get(fault.get("kind"))
        robot = fault.get("robot")
        if event is None or not isinstance(robot, int):
            continue
        detail = fault.get("detail") if isinstance(fault.get("detail"), dict) else {}
        entry = {"event": event, "tick": fault.get("tick")}
        if event == "join":
            entry |= {k: detail[k] for k in ("host", "address", "rejoin", "restart") if k in detail}
        else:
            entry["reason"] = detail.get("reason", "crashed (injected)")
        out.setdefault(robot, []).append(entry)
    return dict(sorted(out.items()))


def membership_summary(run: RunLog) -> dict:
    """Counts over the run: joins, rejoins, leaves, the robots that ever left, each
    robot's timeline, and the hosts (by address) robots joined from."""
    lines = timeline(run)
    joins = [e for events in lines.values() for e in events if e["event"] == "join"]
    return {
        "joins": len(joins),
        "rejoins": sum(bool(e.get("rejoin")) for e in joins),
        "leaves": sum(e["event"] == "leave" for events in lines.values() for e in events),
        "left": [r for r, events in lines.items() if any(e["event"] == "leave" for e in events)],
        "hosts": sorted({e.get("address") or e.get("host") or "?" for e in joins}),
        "timeline": {str(r): events for r, events in lines.items()},
    }
