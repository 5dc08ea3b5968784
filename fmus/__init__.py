"""Thin pythonfmu adapters over `parafoil_cosim.models`, and their build.

* `common`: the adapter base (`AdapterBase`, `ComponentAdapter`, `Var`): variables generated
  from a component's declarations (`models.components`), an enriched modelDescription, the
  full FMU state without pickle, errors logged instead of raised.
* `parafoil9dof`, `wind_atmosphere`, `ndi_controller`: the three slave templates
  (Parafoil9DOF, WindAtmosphere, NDIController), each a few lines over its component.
* `build`: `build_fmus(out_dir, names=None)`; bundles the model package into each FMU
  under a name of its own (a digest of its code: the FMUs of a build share it).
* `host_env`: the environment (LD_PRELOAD of libpython, PYTHONHOME, PYTHONPATH) a C/C++
  FMI importer needs for these FMUs.
"""
