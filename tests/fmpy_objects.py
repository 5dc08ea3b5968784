"""Counting the fmpy objects the master creates (the tests of its reuse of FMU objects)."""


def fmpy_objects_created(monkeypatch, slave_class) -> list:
    """A list that gets the model identifier of every fmpy `slave_class` object created from
    now on in this test (its __init__ wrapped), with the master's idle FMU objects emptied, so
    that a first run creates its own."""
    from parafoil_cosim.orchestration.master import FMUUnit

    created = []
    init = slave_class.__init__

    def counting(self, **kw):
        created.append(kw["modelIdentifier"])
        init(self, **kw)

    monkeypatch.setattr(slave_class, "__init__", counting)
    monkeypatch.setattr(FMUUnit, "_idle", {})
    return created
