"""A function run in a child killed at its N-th write, as a crash (SIGKILL, power loss)."""

import os

# The calls through which vtr changes the disk: a fault point before each one.
_FAULT_CALLS = ("replace", "rename", "unlink", "rmdir", "mkdir", "fsync", "ftruncate", "write")
KILLED = 137


def killed_at(point: int, fn) -> int:
    """Run ``fn`` in a forked child that dies (os._exit, no cleanup, as SIGKILL) at its
    ``point``-th call that writes; its exit code: KILLED, or 0 when it finished before it."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        code = 1
        try:
            seen = [0]

            def fault(name, real):
                def call(*a, **k):
                    seen[0] += 1
                    if seen[0] == point:
                        os._exit(KILLED)
                    return real(*a, **k)
                return call

            for name in _FAULT_CALLS:
                setattr(os, name, fault(name, getattr(os, name)))
            fn()
            code = 0
        finally:
            os._exit(code)
    return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])
