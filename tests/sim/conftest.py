import numba
import pytest


@pytest.fixture(scope="module")
def one_numba_thread():
    """Run the partition kernels on one thread: on a small shared machine numba's parallel
    kernels slow down several-fold when other jobs hold the cores (seen: ch4-s1 3 s on one
    thread, 21 s on two busy cores), and the preset runs are small."""
    old = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(old)
