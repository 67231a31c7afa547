import os

# Before torch loads (see nerfaug.cli): passive OpenMP waiting keeps 2 shared cores from thrashing.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("MUJOCO_GL", "egl")
