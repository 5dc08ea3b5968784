"""Physics and control laws of the parafoil-payload co-simulation, as plain Python.

No FMI code lives here. Every module uses relative imports only, so that the FMU
build can bundle this package under a name unique to the build.
"""

from . import compiled as _compiled

# a binary compiled from an older text of its module never shadows the source (models.compiled)
_compiled.guard(__name__, __path__, _compiled.MODELS + (_compiled.ADAPTER,),
                _compiled.COMPILED_AS["models"])
