"""The reaper of a local Ray instance: :class:`gridnav.parallel.ray_executor._Reaper` runs this
file with ``python -I`` (standard library only). It reads process ids from stdin, one per line,
and follows their descendants through /proc every 0.5 s; when stdin closes (the gridnav process
ended, however it ended), it kills every one still alive. A pid reused by another process, told
apart by its start time, is spared."""

import os
import select
import signal


def stat(pid: int):
    """(parent id, start time in ticks since boot) of ``pid``, or None when it is gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            data = f.read()
    except OSError:
        return None
    fields = data[data.rindex(b")") + 2:].split()
    return int(fields[1]), fields[19]


def children(pid: int) -> list[int]:
    out: list[int] = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                out += [int(c) for c in f.read().split()]
    except OSError:
        pass
    return out


def alive(pid: int, started) -> bool:
    s = stat(pid)
    return s is not None and s[1] == started


def scan(known: dict) -> None:
    """Add the descendants of the known processes still alive to ``known`` (pid -> start time)."""
    stack = [p for p, t in list(known.items()) if alive(p, t)]
    while stack:
        for c in children(stack.pop()):
            s = stat(c)
            if s is not None and c not in known:
                known[c] = s[1]
                stack.append(c)


def main() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    known: dict = {}
    buf = b""
    while True:
        if select.select([0], [], [], 0.5)[0]:
            chunk = os.read(0, 4096)
            if not chunk:
                break
            *lines, buf = (buf + chunk).split(b"\n")
            for pid in (int(t) for line in lines for t in line.split()):
                s = stat(pid)
                if s is not None:
                    known[pid] = s[1]
        scan(known)
    scan(known)
    for pid, t in known.items():
        if alive(pid, t):
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass


if __name__ == "__main__":
    main()
