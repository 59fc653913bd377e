"""What the bench scripts record about the machine, and how they name and write their JSON files in
benches/results/ (scripts/performance_doc.py reads them).

Standard library only, and no regiontrack: benches/plants.py's parent process imports this module and
leaves regiontrack to its children.
"""
from __future__ import annotations

import datetime
import json
import os
import platform
import re
import subprocess

#: The folder of the bench scripts' JSON files.
RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")


def cpu_model() -> str:
    """The CPU's model name as the kernel reports it (platform.processor() is often empty on Linux)."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def memory_gib() -> float | None:
    """The machine's memory in GiB (one decimal), else None."""
    try:
        with open("/proc/meminfo") as fh:
            kib = next(int(line.split()[1]) for line in fh if line.startswith("MemTotal:"))
        return round(kib / 2**20, 1)
    except (OSError, StopIteration):
        return None


def machine(details: bool = False) -> dict:
    """The record's "machine": the CPU's model, the architecture and the core count; with `details` also
    the memory in GiB and the OS."""
    record: dict = {"cpu": cpu_model(), "arch": platform.machine(), "cores": os.cpu_count()}
    if details:
        record.update(memory_gib=memory_gib(), os=platform.platform())
    return record


def utc_now() -> str:
    """The record's "date": now in UTC, to the second (2026-12-22T01:06:30Z)."""
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def file_name(record: dict) -> str:
    """The JSON file's name of a run: [<kind>_]<cpu>_<CPU path>_[quick_]<time>.json, from the record's
    "kind" (benches/compare.py's records have none), machine, CPU path, settings and date."""
    slug = re.sub(r"[^a-z0-9]+", "-", record["machine"]["cpu"].lower()).strip("-") or "unknown-cpu"
    stamp = record["date"].replace(":", "").replace("-", "")
    kind = f"{record['kind']}_" if record.get("kind") else ""
    quick = "quick_" if record.get("settings", {}).get("quick") else ""
    return f"{kind}{slug}_{record['cpu_path']}_{quick}{stamp}.json"


def save(record: dict, folder: str = RESULTS) -> str:
    """Writes one run's JSON into `folder` under file_name(record), atomically (a temporary file, then a
    rename); returns the path."""
    os.makedirs(folder, exist_ok=True)
    path = os.path.join(folder, file_name(record))
    with open(path + ".tmp", "w") as fh:
        json.dump(record, fh, indent=2)
        fh.write("\n")
    os.replace(path + ".tmp", path)
    return path


def commit_of(folder: str) -> str:
    """The commit line scripts/baseline.sh wrote into `folder`, else that of the git tree there, else
    "unknown"."""
    try:
        with open(os.path.join(folder, "COMMIT")) as fh:
            return fh.read().strip() or "unknown"
    except OSError:
        pass
    try:
        out = subprocess.run(["git", "-C", folder, "log", "-1", "--format=%H %s"], capture_output=True, text=True,
                             check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", folder, "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True).stdout.strip()
        return out + (" (with uncommitted changes)" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
