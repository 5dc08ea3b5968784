"""Thin pythonfmu adapters over `parafoil_cosim.models`, and their build.

* `common`: the adapter base (`AdapterBase`, `Var`): declared variables, enriched
  modelDescription, full FMU state without pickle, errors logged instead of raised.
* `parafoil9dof`: the Parafoil9DOF slave template (the 9-DOF plant).
* `build`: `build_fmus(out_dir, names=None)`; bundles the model package into each FMU
  under a name unique to the FMU and build.
* `host_env`: the environment (LD_PRELOAD of libpython, PYTHONHOME, PYTHONPATH) a C/C++
  FMI importer needs for these FMUs.
"""
