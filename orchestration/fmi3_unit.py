"""The master's unit for an FMI 3.0 FMU (`--fmi-version 3`), beside master.FMUUnit for FMI 2.0.

The same stepping as FMUUnit: one batched fmi3SetFloat64 of the unit's connected inputs, one
fmi3DoStep and one batched fmi3GetFloat64 of its outputs per step, made from C where
`fmi_calls` is compiled, else through ctypes handles built once. FMI 3.0 carries some variables as other types than Float64 (modelDescription.xml of the
FMI 3.0 builds): Boolean flags, Int32 counts and modes, Enumerations. The master keeps every
signal as a float, so the conversion happens here, at the edge:

* outputs of another type are read with their own call and recorded as floats (True = 1.0,
  an Int32 or an Enumeration's item number as it is), the values the FMI 2.0 build's Real
  outputs have, so that both builds record the same numbers;
* an input or parameter of another type is set with its own call: a number as an Int32, a
  truth value as a Boolean, an Enumeration from its item's name (matched as the components
  match their choices, case-insensitive) or number, text as a String;
* a connection feeds a non-Float64 input from a Float64 output through the same typed set
  (the built-in systems connect Float64 to Float64 only).
"""

from __future__ import annotations

from .master import CoSimError, FMUUnit, _address, fmi_calls

_FMI3_STATUS = {0: "fmi3OK", 1: "fmi3Warning", 2: "fmi3Discard", 3: "fmi3Error", 4: "fmi3Fatal"}


class FMU3Unit(FMUUnit):
    """An FMI 3.0 FMU instance through fmpy's FMU3Slave, with batched value references."""

    def instantiate(self):
        import ctypes

        from fmpy.fmi3 import FMU3Slave, fmi3Boolean, fmi3Float64, fmi3ValueReference

        def logger(env, status, category, message):
            text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
            cat = category.decode("utf-8", "replace") if isinstance(category, bytes) else str(category)
            self._log.append((int(status), cat, text))

        self.fmu = self._take_idle() or FMU3Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                                                  modelIdentifier=self.model, instanceName=self.instance)
        self.fmu.instantiate(loggingOn=True, logMessage=logger)    # fmpy keeps the callback alive
        self.live = True
        self._ct = (ctypes, fmi3Float64, fmi3ValueReference)
        # straight to the FMU's functions (see FMUUnit.instantiate), the arguments built once
        lib = ctypes.CDLL(self.fmu.dll._name, handle=self.fmu.dll._handle)
        self._comp = ctypes.c_void_p(self.fmu.component)
        self._set_real, self._get_real, self._do_step = lib.fmi3SetFloat64, lib.fmi3GetFloat64, lib.fmi3DoStep
        self._set_real.restype = self._get_real.restype = self._do_step.restype = ctypes.c_int
        # the out-arguments as the addresses of buffers kept here (cheaper per call than
        # converting pointer objects)
        self._do_step.argtypes = (ctypes.c_void_p, ctypes.c_double, ctypes.c_double, fmi3Boolean,
                                  ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p)
        self._step_out = [fmi3Boolean(), fmi3Boolean(), fmi3Boolean(), fmi3Float64()]
        self._step_refs = tuple(ctypes.addressof(x) for x in self._step_out)

    @staticmethod
    def _free(fmu) -> None:
        fmu.fmi3FreeInstance(fmu.component)

    def _check(self, fname, status):
        if status > 1:    # fmi3Warning
            raise CoSimError(f"{fname} returned {_FMI3_STATUS.get(status, status)}", self.instance)

    # ----- the typed edge ---------------------------------------------------------------------

    def _reader(self, names):
        """How to read the outputs `names` as floats: one batched call per FMI 3.0 type among
        them (Float64 first), each [(function, value references, count, buffer, positions)]."""
        ctypes, _fmi3Float64, fmi3ValueReference = self._ct
        from fmpy.fmi3 import fmi3Boolean, fmi3Float64, fmi3Int32, fmi3Int64

        c_types = {"Float64": fmi3Float64, "Boolean": fmi3Boolean, "Int32": fmi3Int32, "Enumeration": fmi3Int64}
        calls = {"Float64": "fmi3GetFloat64", "Boolean": "fmi3GetBoolean", "Int32": "fmi3GetInt32",
                 "Enumeration": "fmi3GetInt64"}
        groups: dict[str, list] = {}
        for i, name in enumerate(names):
            v = self._vr(name)
            if v.type not in c_types:
                raise CoSimError(f"{self.instance} ({self.model}): output {v.name} has type {v.type}, which "
                                 f"the master cannot record as a number", self.instance)
            groups.setdefault(v.type, []).append((i, v.valueReference))
        lib = ctypes.CDLL(self.fmu.dll._name, handle=self.fmu.dll._handle)
        reader = []
        for kind in sorted(groups, key=lambda k: k != "Float64"):
            items = groups[kind]
            fn = getattr(lib, calls[kind])
            fn.restype = ctypes.c_int
            vr = (fmi3ValueReference * len(items))(*[r for _i, r in items])
            reader.append((fn, calls[kind], vr, ctypes.c_size_t(len(items)), (c_types[kind] * len(items))(),
                           [i for i, _r in items]))
        return len(names), reader

    def _read(self, reader):
        n, groups = reader
        if len(groups) == 1 and groups[0][1] == "fmi3GetFloat64":       # the usual case: all Float64
            fn, call, vr, c_n, buf, _pos = groups[0]
            status = fn(self._comp, vr, c_n, buf, c_n)
            if status > 1:
                self._check(call, status)
            return buf[:]
        out = [0.0] * n
        for fn, call, vr, c_n, buf, positions in groups:
            status = fn(self._comp, vr, c_n, buf, c_n)
            if status > 1:
                self._check(call, status)
            for i, value in zip(positions, buf):
                out[i] = float(value)        # True = 1.0; an Int32 or an item number as it is
        return out

    def bind(self, inputs, outputs):
        ctypes, fmi3Float64, fmi3ValueReference = self._ct
        self.inputs, self.outputs = list(inputs), list(outputs)
        floats = [n for n in inputs if self._vr(n).type == "Float64"]
        self._typed_inputs = [(i, n) for i, n in enumerate(inputs) if self._vr(n).type != "Float64"]
        self._float_inputs = [i for i, n in enumerate(inputs) if self._vr(n).type == "Float64"]
        self._in_vr = (fmi3ValueReference * len(floats))(*[self._vr(n).valueReference for n in floats])
        self._in_buf = (fmi3Float64 * len(floats))()
        self._c_n_in = ctypes.c_size_t(len(floats))
        self._out_reader = self._reader(self.outputs)
        calls = fmi_calls()
        self._calls = None
        if calls is not None:
            # the Float64 calls and the step from C (master.FMUUnit.bind); inputs of other types
            # and outputs of several types keep the methods below
            c = self._calls = calls.FmiCalls(3, self._comp.value, _address(ctypes, self._set_real),
                                             _address(ctypes, self._get_real), _address(ctypes, self._do_step),
                                             list(self._in_vr), self._float_vrs(self.outputs) or [], self._check,
                                             self._terminated)
            self.do_step = c.do_step
            if not self._typed_inputs:
                self.set_inputs = c.set_inputs
            self.get_outputs = c.get_outputs if self._float_vrs(self.outputs) is not None else \
                self._c_reader(calls, self._out_reader)

    def _float_vrs(self, names):
        """The value references of `names` if all are Float64, else None."""
        vs = [self._vr(n) for n in names]
        return [v.valueReference for v in vs] if all(v.type == "Float64" for v in vs) else None

    def _c_reader(self, calls, reader):
        """`_read` of outputs of several types from C (fmi_calls.Fmi3Reader): its read method."""
        ctypes = self._ct[0]
        n, groups = reader
        return calls.Fmi3Reader(self._comp.value, n, [(call, _address(ctypes, fn), list(vr), list(pos))
                                                      for fn, call, vr, _c_n, _buf, pos in groups],
                                self._check).read

    def _terminated(self):
        raise CoSimError("fmi3DoStep asked to terminate the simulation", self.instance)

    def bind_fast(self, names):
        self._fast_reader = self._reader(list(names))
        vrs = self._float_vrs(list(names))
        if self._calls is not None:
            if vrs is not None:
                self._calls.bind_fast(vrs)
                self.get_fast = self._calls.get_fast
            else:
                self.get_fast = self._c_reader(fmi_calls(), self._fast_reader)

    def get_fast(self):
        return self._read(self._fast_reader)

    def get_outputs(self):
        return self._read(self._out_reader)

    def set_inputs(self, values):
        if self._typed_inputs:
            for i, name in self._typed_inputs:
                self._set(name, values[i])
            values = [values[i] for i in self._float_inputs]
        buf = self._in_buf
        buf[:] = values
        status = self._set_real(self._comp, self._in_vr, self._c_n_in, buf, self._c_n_in)
        if status > 1:
            self._check("fmi3SetFloat64", status)

    def _set(self, name, value):
        v = self._vr(name)
        vr = [v.valueReference]
        if v.type == "Float64":
            self.fmu.setFloat64(vr, [float(value)])
        elif v.type == "Int32":
            self.fmu.setInt32(vr, [int(value)])
        elif v.type == "Boolean":
            self.fmu.setBoolean(vr, [bool(value)])
        elif v.type == "Enumeration":
            self.fmu.setInt64(vr, [self._item(v, value)])
        else:
            self.fmu.setString(vr, [str(value)])

    def _item(self, v, value) -> int:
        """The item number of an Enumeration's value: an item's name or number."""
        items = [(i.name, int(i.value)) for i in v.declaredType.items]
        if isinstance(value, int) and not isinstance(value, bool) and value in [n for _name, n in items]:
            return value
        text = str(value).strip().lower()
        for name, number in items:
            if name.lower() == text:
                return number
        raise CoSimError(f"{self.instance} ({self.model}): {v.name} = {value!r} is not one of "
                         f"{', '.join(name for name, _n in items)}", self.instance)

    # ----- stepping ---------------------------------------------------------------------------

    def initialize(self, t0, t_stop):
        self.fmu.enterInitializationMode(startTime=t0, stopTime=t_stop)
        for name, value in getattr(self, "_pending", []):
            self._set(name, value)
        self._pending = []
        self.fmu.exitInitializationMode()

    def do_step(self, t, h):
        event, terminate, early, last = self._step_refs
        status = self._do_step(self._comp, t, h, True, event, terminate, early, last)
        if status > 1:
            self._check("fmi3DoStep", status)
        if self._step_out[1].value:
            self._terminated()
