"""Suite-wide test settings."""

import pytest
from threadpoolctl import threadpool_limits


@pytest.fixture(autouse=True, scope="session")
def single_threaded_blas():
    """One BLAS thread: the suite's matrices are small and the 2-core CI machine also runs the
    services under test, so BLAS threads only wait on each other (measured 3-40x slower)."""
    with threadpool_limits(limits=1):
        yield


@pytest.fixture(autouse=True, scope="session")
def compiled_psom_search():
    """Compile the PSOM's search kernels once, before any test starts a service: a clean
    checkout has no numba cache, and services compiling it at once would each spend 10-20 s
    of CPU while their tests wait for them."""
    from sensorimotor.psom import compile_search

    compile_search()
