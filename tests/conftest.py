import logging
import os

import pytest
from hypothesis import settings

# CI runs are reproducible: the same examples every run (derandomize), no example database
# carried between runs, and a failing example printed as a blob to replay. Local runs keep
# Hypothesis' random exploration; HYPOTHESIS_PROFILE=ci gives the CI behaviour anywhere.
settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
CI = os.environ.get("CI", "").lower() in ("1", "true")
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if CI else "default"))


@pytest.fixture(scope="module")
def cluster():
    """A Dask LocalCluster of 2 worker processes on loopback: (scheduler address, client)."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None,
                                  silence_logs=logging.ERROR) as lc, \
            distributed.Client(lc, set_as_default=False) as client:
        assert lc.scheduler_address.startswith("tcp://127.0.0.1:")
        yield lc.scheduler_address, client
