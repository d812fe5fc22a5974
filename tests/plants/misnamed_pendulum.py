"""The test pendulum as a user might first write it: ``name="pendulum"``, not its module path.
The registry names it by the path it was found by (tests/plants/test_third_plant.py)."""
import dataclasses

from tests.plants.pendulum import SYSTEM as _PENDULUM

SYSTEM = dataclasses.replace(_PENDULUM, name="pendulum")
