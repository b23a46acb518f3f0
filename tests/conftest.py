"""Shared fixtures: the ci profile, and one results folder per test session for the notebooks."""
from __future__ import annotations

import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

from rfstudy.core.runtime import limit_threads, pin_arithmetic  # noqa: E402

pin_arithmetic()  # before NumPy and torch load: the arithmetic the README names (rfstudy.core.runtime)
limit_threads()  # small matrices: BLAS threading only costs (see rfstudy.core.runtime)


@pytest.fixture(scope="session")
def ci_params():
    from rfstudy.core.params import load

    return load("ci")


@pytest.fixture(scope="session")
def session_results(tmp_path_factory):
    """One results folder shared by every notebook test, as `regenerate` shares results/<profile>/,
    and, as `regenerate` does, one Dask LocalCluster whose address the notebook kernels inherit
    (RFSTUDY_SCHEDULER), so their closed-loop runs take the default (Dask) path."""
    from rfstudy.study import executor as ex

    cluster = ex.start_local_cluster(2)
    saved = os.environ.get(ex.SCHEDULER_ENV)
    os.environ[ex.SCHEDULER_ENV] = cluster.scheduler_address
    yield tmp_path_factory.mktemp("results-ci")
    if saved is None:
        os.environ.pop(ex.SCHEDULER_ENV, None)
    else:
        os.environ[ex.SCHEDULER_ENV] = saved
    ex.shutdown()       # this process's clients of the cluster first: a client left connected to a
    cluster.close()     # closed scheduler keeps reconnecting and prints tracebacks at exit


@pytest.fixture(scope="module")
def torch_one_thread():
    """The CI machine is small and shared: one torch thread avoids oversubscription."""
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


def pytest_collection_modifyitems(config, items):
    """The notebook-number tests read what the notebook tests wrote: run them last (stable order)."""
    items.sort(key=lambda item: item.path.name == "test_notebook_numbers.py")
