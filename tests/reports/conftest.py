"""Fixtures of the report tests (synthetic trial folders: tests/reports/synthetic.py)."""
import pytest


@pytest.fixture
def ray_cleanup():
    yield
    import ray

    if ray.is_initialized():
        ray.shutdown()
