"""Nothing the study starts listens beyond the loopback interface (unless the user points
``--scheduler`` at a cluster of their own): the LocalCluster's scheduler, workers, nannies and
dashboard, and the notebook kernels that ``regenerate`` starts."""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import psutil

REPO = Path(__file__).resolve().parent.parent
LOOPBACK = {"127.0.0.1", "::1"}


def listening(pid: int) -> set[tuple[int, str, int]]:
    """``(pid, address, port)`` of every listening TCP socket of ``pid`` and its descendants."""
    found = set()
    try:
        root = psutil.Process(pid)
        procs = [root, *root.children(recursive=True)]
    except psutil.NoSuchProcess:
        return found
    for p in procs:
        try:
            for c in p.net_connections(kind="inet"):
                if c.status == psutil.CONN_LISTEN:
                    found.add((p.pid, c.laddr.ip, c.laddr.port))
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return found


def test_the_local_cluster_listens_on_loopback_only():
    from rfstudy.study import executor as ex

    cluster = ex.start_local_cluster(1)
    try:
        sockets = listening(os.getpid())
        ports = {port for _, _, port in sockets}
        dashboard = int(cluster.dashboard_link.split(":")[2].split("/")[0])
        assert dashboard in ports                                # the dashboard is served ...
        import urllib.request

        page = urllib.request.urlopen(cluster.dashboard_link, timeout=30).read().decode(errors="replace")
        assert "needs bokeh" not in page.lower() and "<html" in page.lower()   # bokeh is pinned: a real page
        assert len(sockets) >= 3                                 # ... with the scheduler and a worker
        assert {ip for _, ip, _ in sockets} <= LOOPBACK, sorted(sockets)   # ... on loopback only
    finally:
        cluster.close()


def test_a_regenerate_listens_on_loopback_only(tmp_path):
    """Polls every socket that a running ``regenerate`` (its cluster and its notebook kernel) listens
    on, from start to exit, the kernel's included (its messages go over IPC sockets)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "rfstudy", "regenerate", "--profile", "ci", "--only", "01",
                             "--out", str(tmp_path / "out")], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    seen: set[tuple[int, str, int]] = set()
    kernels: set[int] = set()
    deadline = time.monotonic() + 600
    while proc.poll() is None and time.monotonic() < deadline:
        seen |= listening(proc.pid)
        try:
            kernels |= {c.pid for c in psutil.Process(proc.pid).children(recursive=True)
                        if "ipykernel" in " ".join(_cmdline(c.pid))}
        except psutil.NoSuchProcess:
            pass
        time.sleep(0.2)
    out = proc.communicate(timeout=60)[0]
    assert proc.returncode == 0, out[-2000:]
    assert seen and kernels, f"no cluster socket or no kernel seen: {sorted(seen)}, {kernels}"
    assert {ip for _, ip, _ in seen} <= LOOPBACK, sorted(seen)     # kernels' sockets included
    assert "; dashboard http://127.0.0.1:" in out                   # its link is printed, on loopback


def _cmdline(pid: int) -> list[str]:
    try:
        return psutil.Process(pid).cmdline()
    except (psutil.NoSuchProcess, psutil.AccessDenied):
        return []
