"""The simulated lab (MuJoCo): scenes, objects, tasks, scripted experts, recording, capture, ground truth.

A client of the nerfaug library, like a real robot would be: the library never imports `nerfaug.sim`.
"""

from nerfaug.sim.render import ensure_gl_backend

ensure_gl_backend()  # before anything imports mujoco
