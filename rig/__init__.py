"""Running the whole rig: the main job (all services as processes), single headless trials,
and in-process batch simulation of the same cores for fast pilot studies."""
