"""``humanx bench ...``: the benchmarks. Results are copied into benchmarks/NOTES.md by hand.

==============  ======================================  =========================================
command         module                                   what
==============  ======================================  =========================================
``data``        :mod:`humanx_jax.bench.data`             featurising an InterHuman-sized set
``serve``       :mod:`humanx_jax.bench.serve`            the live server fed at 30 Hz, end to end
``step``        :mod:`humanx_jax.bench.step`             the interaction step, frame by frame
``planner``     ``humanx_jax/planner/bench.py``          planner window latency and throughput
``env, train``  ``train/bench_tracker.py``               tracking env and PPO steps/s
==============  ======================================  =========================================

The planner's benchmark stays beside the planner and the tracker's beside its training loop
(``train/``: a core package may not import it).
"""

from humanx_jax.bench.data import bench_data  # noqa: F401 (humanx_jax.bench.bench_data)
