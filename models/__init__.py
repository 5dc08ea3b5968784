"""Physics and control laws of the parafoil-payload co-simulation, as plain Python.

No FMI code lives here. Every module uses relative imports only, so that the FMU
build can bundle this package under a name unique to the build.
"""
