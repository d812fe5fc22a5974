"""The top layer: the MuJoCo software-in-the-loop harness (sim.sil) and the env benchmark.
It may import every other layer; nothing imports it."""
