"""How the static ground-reaction-force estimate (the deployable augmentation: joint torques
through the foot Jacobian) compares with MuJoCo's contact forces, standing and under random
joint-target perturbations, bounded (the augmentation, saturating at GRF_MAX) and unbounded
(divided by det(J)^2 + 1e-8, as before issue 23) on the same states:
    PYTHONPATH=. python -m tests.plants.grf_compare"""
import numpy as np

from plants.augment import numpy_function, select
from plants.batch_env import make_task
from plants.systems.quadruped import AUG_SYMBOLS, GRF_MAX, LEGS, Q0, QUADRUPED
from tests.plants.test_quadruped_force_bound import _unbounded

both = select(QUADRUPED.augmentations, QUADRUPED.augmentation_groups, "both")
names = [a.name for a in both]
f = numpy_function(AUG_SYMBOLS, both)
raw = _unbounded()
gi = [names.index(f"grf_sq_{leg}") for leg in LEGS]
task = make_task(QUADRUPED, 256, "both", seed=0, nthread=1, noise=False)
task.reset()
task.observe()
E, U, T = [], [], []
rng = np.random.default_rng(0)
for k in range(300):
    task.step(rng.uniform(-0.3, 0.3, (256, 12)) if k > 100 else np.zeros((256, 12)))
    task.observe()
    st = task.state()
    x = np.concatenate([st, st[:, Q0:Q0 + 12]], 1)
    E.append(np.sqrt(f(x)[:, gi] / 1e-3))
    U.append(np.sqrt(raw(x) / 1e-3))
    s = task._sensordata
    T.append(np.stack([np.linalg.norm(s[:, a + 1:a + 4], axis=1) for a in task._grf], 1))
E, U, T = (np.concatenate(v).ravel() for v in (E, U, T))
c = T > 5
print(f"{c.sum()} foot samples in contact (> 5 N), {(T == 0).sum()} in the air; GRF_MAX {GRF_MAX:g} N")
for name, est in (("bounded", E), ("unbounded", U)):
    r = np.abs(est[c] / T[c] - 1)
    print(f"{name:9s}: in contact corr {np.corrcoef(est[c], T[c])[0, 1]:.3f}, median "
          f"|est/true - 1| {np.median(r):.3f}, p90 {np.quantile(r, 0.9):.3f}; in the air median "
          f"{np.median(est[T == 0]):.2f} N, p90 {np.quantile(est[T == 0], 0.9):.2f} N; scaled "
          f"input max {(est ** 2 * 1e-3).max():.1f}, p99.9 {np.quantile(est ** 2 * 1e-3, 0.999):.2f}")
print(f"true force in contact: median {np.median(T[c]):.1f} N, p99 {np.quantile(T[c], 0.99):.1f} N, "
      f"max {T.max():.1f} N")
