"""Peer optimisers: thin adapters over other libraries' own ask/tell APIs (optional extra ``peers``).

=============  =========================================================  ======================
method         library object                                             resume
=============  =========================================================  ======================
``optuna-tpe`` ``optuna.samplers.TPESampler`` in an in-memory study        replay of the history
``optuna-gp``  ``optuna.samplers.GPSampler`` in an in-memory study         replay of the history
``ax``         ``ax.api.Client`` (Ax's default generation strategy)       replay of the history
``cma``        ``cma.CMAEvolutionStrategy`` + ``cma.ConstrainedFitnessAL`` replay of the history
``cobyqa``     ``scipy.optimize.minimize(method="COBYQA")``, restarts      chains re-run on the told data
``cobyla``     ``scipy.optimize.minimize(method="COBYLA")``, restarts      chains re-run on the told data
``de``         ``scipy.optimize.differential_evolution``                   chains re-run on the told data
``egobox``     ``egobox.Egor.suggest`` (constrained EGO)                  none needed (a function of the data)
=============  =========================================================  ======================

Install with ``pip install 'wingbo[peers]'``; a method whose package is missing fails with
one line saying so (``MethodUnavailableError``). Modules are imported by the registry on first
use, and each imports its library only when an optimiser is made (Ax takes seconds to import).
"""
