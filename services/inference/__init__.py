"""The inference service: HMM goal inference over grasps (paper Eqs. 1-5, the brief's choices).

- ``hmm``: GraspHMM, the belief over (goal, grasp) states and its O(N) forward step.
- ``observation``: the reward R_x(s, u) of Eq. 3 and the Boltzmann likelihood of Eq. 4.
- ``reward_model``: the same rewards and likelihoods, fast, for one scene.
- ``estimator``: GoalEstimator, the I/O-free core (UserCommand + RobotState -> Belief).
- ``config``: InferenceConfig, the study defaults and the calibrated beta.
- ``approach``: simulated modal operators approaching a grasp (calibration and tests).
- ``node`` / ``__main__``: the zenoh node, ``python -m services.inference``.
"""
