"""Fixtures for the batch tests: the input folder and one reference batch run, shared by the
tests that compare against it."""

from __future__ import annotations

from functools import partial

import pytest

from agpipe.batch import BatchOptions, ProcessPool, run_batch
from tests.batch.files import Inputs, Reference, make_inputs, read_summary


@pytest.fixture(scope="session")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> Inputs:
    return make_inputs(tmp_path_factory.mktemp("inputs"))


@pytest.fixture(scope="session")
def reference(inputs: Inputs, tmp_path_factory: pytest.TempPathFactory) -> Reference:
    out = tmp_path_factory.mktemp("reference")
    report = run_batch(inputs.many_csv, out, partial(ProcessPool, 2), BatchOptions())
    return Reference(out, report, read_summary(out))
