"""The independent signed-distance reference behind `gen_reference.py`: the URDF model and
its forward kinematics (`model`), the exact distance kernels (`kernels`), the convex-hull
check (`hull`), the batched pair evaluation and the python-fcl comparison (`evaluate`), and
the configuration sampler (`sampling`). Nothing here imports the project's code."""
