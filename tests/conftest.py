"""Shared fixtures: the ci profile, and one results folder per test session for the notebooks."""
from __future__ import annotations

import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small matrices: threading only costs (see rfstudy/__init__.py)


@pytest.fixture(scope="session")
def ci_params():
    from rfstudy.params import load

    return load("ci")


@pytest.fixture(scope="session")
def session_results(tmp_path_factory):
    """One results folder shared by every notebook test, as `regenerate` shares results/<profile>/."""
    return tmp_path_factory.mktemp("results-ci")
