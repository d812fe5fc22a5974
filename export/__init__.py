"""export: checkpoint -> deployable policy -> C99 / Eigen C++, its cost report and parity proof.

``python -m export RUN_DIR --out DIR`` (or ``--torch-module``, ``--sb3-zip``, ``--rsl-rl``);
``make export-c`` exports the latest ``make train-min`` run into ``build/export/<name>/``.
"""
__version__ = "0.1.0"
"""generator version, written into every generated file's banner"""
