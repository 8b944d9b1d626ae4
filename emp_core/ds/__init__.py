"""Dynamical systems: mixtures and clustering, Lyapunov functions and LMIs, LPV-DS, quaternion DS,
the SE(3) policy, its certificate and the reproduction check.

* :mod:`~emp_core.ds.mixture` -- the Gaussian mixture value object (posteriors, densities);
* :mod:`~emp_core.ds.gmm` -- directionality-aware clustering of a demonstration into it;
* :mod:`~emp_core.ds.lyapunov` -- P-QLF estimators of the Lyapunov matrix P
  (:mod:`~emp_core.ds.lyapunov_ipm`: their interior-point method);
* :mod:`~emp_core.ds.lmi` -- the certified least-squares fit of the A_k
  (:mod:`~emp_core.ds.lmi_ipm`: its interior-point method);
* :mod:`~emp_core.ds.linalg` -- the small-matrix kernels both solvers share, and the LMI
  eigenvalues;
* :mod:`~emp_core.ds.lpvds` -- the position LPV-DS; :mod:`~emp_core.ds.quaternion_ds` -- the
  orientation DS in the tangent chart at the attractor;
* :mod:`~emp_core.ds.certificate` -- the stability certificate of a policy;
* :mod:`~emp_core.ds.policy` -- the SE(3) policy learned from one demonstration;
* :mod:`~emp_core.ds.reproduction` -- the choice of K by how well the policy reproduces the demo.

Dependencies (no cycles): linalg <- lmi_ipm <- lmi and linalg <- lyapunov_ipm <- lyapunov;
(linalg, lmi, lyapunov, mixture) <- lpvds, quaternion_ds <- certificate <- policy (which also
uses gmm) <- reproduction.
"""
