"""Learned models (diffusion planner, SAC follower, costmaps): built on ``sim``. Arrives with issues 4 and 6."""
