"""Shared helpers of the benchmark scripts: the machine header and a timer.

Benchmarks print figures; they assert nothing. The machine this project is
measured on is shared with other work, so every figure is the best (and the
median) of several repeats, and comparisons are ratios measured in the same run.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

__all__ = ["REPO", "Timing", "cpu_model", "fit_line", "print_header", "time_call", "versions"]

REPO = Path(__file__).resolve().parents[1]


def cpu_model() -> str:
    """The CPU model name from /proc/cpuinfo (or the platform's guess)."""
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


_DISTRIBUTIONS = {"rclpy": "ros-jazzy-rclpy"}  # module -> pip distribution, where they differ


def versions(modules: Iterable[str]) -> str:
    """``name version`` for each installed module (from its distribution), ``name missing`` otherwise."""
    from importlib import metadata

    out = []
    for name in modules:
        try:
            out.append(f"{name} {metadata.version(_DISTRIBUTIONS.get(name, name))}")
        except metadata.PackageNotFoundError:
            out.append(f"{name} missing")
    return ", ".join(out)


def _git_commit() -> str:
    try:
        head = subprocess.run(
            ["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
            capture_output=True, text=True, check=True, timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head


def print_header(title: str, modules: Iterable[str] = ("numpy", "numba", "mujoco"), extra: Iterable[str] = ()) -> None:
    """Print what was measured, on which machine, with which software, and when."""
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    load = " ".join(f"{v:.2f}" for v in os.getloadavg()) if hasattr(os, "getloadavg") else "n/a"
    blas = {k: v for k, v in os.environ.items() if k.startswith("OPENBLAS_")}
    print(f"# {title}")
    print(
        f"command : "
        f"{Path(sys.executable).relative_to(REPO) if sys.executable.startswith(str(REPO)) else sys.executable} "
        f"{' '.join([Path(sys.argv[0]).resolve().relative_to(REPO).as_posix(), *sys.argv[1:]])}"
    )
    print(
        f"machine : {cpu_model()}, {os.cpu_count()} logical cores ({usable} usable), "
        f"{platform.system()} {platform.release()}"
    )
    print(f"python  : {platform.python_version()}; {versions(modules)}")
    if blas:
        print(f"env     : {' '.join(f'{k}={v}' for k, v in sorted(blas.items()))}")
    print(f"date    : {_dt.datetime.now(_dt.UTC).isoformat(timespec='seconds')}, load average {load}")
    print(f"commit  : {_git_commit()}")
    for line in extra:
        print(line)
    print()


@dataclass(frozen=True)
class Timing:
    """Seconds per call over several repeats."""

    per_call: tuple[float, ...]  # [s], one entry per repeat

    @property
    def best(self) -> float:
        """The fastest repeat [s per call]: the least disturbed by other work on the machine."""
        return min(self.per_call)

    @property
    def median(self) -> float:
        """The median repeat [s per call]."""
        return statistics.median(self.per_call)

    def us(self, scale: float = 1.0) -> str:
        """``best / median`` in microseconds, each divided by ``scale``."""
        return f"{self.best * 1e6 / scale:9.3f} / {self.median * 1e6 / scale:9.3f}"


def time_call(fn: Callable[[], object], *, repeat: int = 7, min_time: float = 0.1, number: int | None = None) -> Timing:
    """Time ``fn()``: ``repeat`` repeats of ``number`` calls (chosen to last ``min_time`` [s] if None)."""
    fn()  # warm up (JIT compilation, caches)
    if number is None:
        number = 1
        while True:
            t0 = time.perf_counter()
            for _ in range(number):
                fn()
            elapsed = time.perf_counter() - t0
            if elapsed >= min_time / 4:
                number = max(1, int(number * min_time / elapsed))
                break
            number *= 4
    per_call = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        per_call.append((time.perf_counter() - t0) / number)
    return Timing(tuple(per_call))


def fit_line(xs: list[float], ys: list[float]) -> tuple[float, float, float]:
    """Least-squares ``y = a + b x``: (a, b, max relative residual)."""
    n = len(xs)
    mx = sum(xs) / n
    my = sum(ys) / n
    sxx = sum((x - mx) ** 2 for x in xs)
    b = sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sxx
    a = my - b * mx
    worst = max(abs(y - (a + b * x)) / y for x, y in zip(xs, ys, strict=True))
    return a, b, worst
