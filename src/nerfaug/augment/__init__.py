"""Augment stage: the pose chain per episode, rendering, compositing, and the pipeline that orders the stages."""
