"""The co-simulation master, scenarios, analyses, campaigns and the command line."""

from ..models import compiled as _compiled

_compiled.guard(__name__, __path__, _compiled.ORCHESTRATION, _compiled.COMPILED_AS["orchestration"])
