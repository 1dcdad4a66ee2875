import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import pytest  # noqa: E402
from cuebench.sim.workbench import pytensor_blas  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

pytensor_blas.configure()   # PyTensor links scipy's OpenBLAS (no "could not link to a BLAS" warning)


@pytest.fixture(autouse=True, scope="session")
def _one_blas_thread():
    with threadpool_limits(limits=1, user_api="blas"):
        yield
