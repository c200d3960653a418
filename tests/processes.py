"""Processes below a process, from /proc (Linux): what an interrupt must leave behind (none)."""

from __future__ import annotations

from pathlib import Path


def alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie waiting for its new parent to reap it has ended)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def descendants(pid: int) -> set[int]:
    """Every live process below ``pid``."""
    parents = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z":
            parents[int(stat.parent.name)] = int(fields[1])
    out, frontier = set(), {pid}
    while frontier:
        frontier = {c for c, pp in parents.items() if pp in frontier} - out
        out |= frontier
    return out


def recording_popen(monkeypatch) -> list:
    """Record every solver child that :mod:`toolbox.sos.interrupt` starts (its Popen objects)."""
    import subprocess

    from toolbox.sos import interrupt

    real, started = subprocess.Popen, []

    def popen(*args, **kwargs):
        started.append(real(*args, **kwargs))
        return started[-1]

    monkeypatch.setattr(interrupt.subprocess, "Popen", popen)
    return started
