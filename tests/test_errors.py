"""The exceptions travel between processes: pickled under their real module path."""

from __future__ import annotations

import multiprocessing
import pickle

import pytest

from dynslam.errors import DynslamError, LogFormatError


def test_errors_pickle_under_their_module() -> None:
    assert DynslamError.__module__ == "dynslam._core"
    again = pickle.loads(pickle.dumps(DynslamError("bad input")))
    assert type(again) is DynslamError and str(again) == "bad input"
    error = LogFormatError("run.log", 12, "expected 180 ranges")
    again = pickle.loads(pickle.dumps(error))
    assert type(again) is LogFormatError and str(again) == "run.log:12: expected 180 ranges"
    assert (again.path, again.line, again.message) == ("run.log", 12, "expected 180 ranges")


def _fail(kind: str) -> None:
    if kind == "log":
        raise LogFormatError("w.log", None, "no scans")
    raise DynslamError("worker input")


def test_an_error_in_a_worker_process_reaches_the_caller() -> None:
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        for kind, text in (("log", "w.log: no scans"), ("core", "worker input")):
            with pytest.raises(DynslamError, match=text) as caught:
                pool.apply(_fail, (kind,))
            assert isinstance(caught.value, LogFormatError) == (kind == "log")
