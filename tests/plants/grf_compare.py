"""How the static ground-reaction-force estimate (the deployable augmentation: joint torques
through the foot Jacobian) compares with MuJoCo's contact forces, standing and under random
joint-target perturbations:  PYTHONPATH=. python -m tests.plants.grf_compare"""
import numpy as np
from plants.augment import numpy_function, select
from plants.batch_env import make_task
from plants.systems.quadruped import AUG_SYMBOLS, LEGS, Q0, QUADRUPED
both = select(QUADRUPED.augmentations, QUADRUPED.augmentation_groups, "both")
names = [a.name for a in both]; f = numpy_function(AUG_SYMBOLS, both)
gi = [names.index(f"grf_sq_{l}") for l in LEGS]
task = make_task(QUADRUPED, 256, "both", seed=0, nthread=1, noise=False)
task.reset(); task.observe()
E, T = [], []
rng = np.random.default_rng(0)
for k in range(300):
    task.step(rng.uniform(-0.3, 0.3, (256, 12)) if k > 100 else np.zeros((256, 12))); task.observe()
    st = task.state()
    est = np.sqrt(f(np.concatenate([st, st[:, Q0:Q0 + 12]], 1))[:, gi] / 1e-3)
    s = task._sensordata
    true = np.stack([np.linalg.norm(s[:, a + 1:a + 4], axis=1) for a in task._grf], 1)
    E.append(est); T.append(true)
E, T = np.concatenate(E).ravel(), np.concatenate(T).ravel()
c = T > 5
print("contact samples", c.sum(), "corr", np.corrcoef(E[c], T[c])[0, 1].round(3),
      "median |est/true-1|", np.median(np.abs(E[c] / T[c] - 1)).round(3),
      "p90", np.quantile(np.abs(E[c] / T[c] - 1), 0.9).round(3))
print("in air (true==0): median est N", np.median(E[T == 0]).round(2), "p90", np.quantile(E[T == 0], 0.9).round(2))
