# Keys every task shares, pulled in by each task yaml's defaults list (its own keys, `_self_`, come
# after and win). The leading underscore keeps it out of the task lists (tests/test_registry.py).
num_points: 100          # cloud points per object (trackrl_core.objects.surface_points; cabinet: on its handle)
cloud_seed: 0
table_half: [0.5, 0.5]   # 1 m x 1 m table; off-table failure outside it
