"""A heading controller that is not ours, for the FMU-level linear analysis: the PD law

    delta_a = K_p (psi_cmd - psi_p) - K_d r_p,

clipped to the brake's travel, computed in doStep from the inputs at t and held over the step
(zero-order hold), as a pythonfmu slave of its own. Its inputs and output carry the names of
our controller FMU's (psi_cmd, psi_p, r_p, delta_a), so a system file wires it in the
controller's place. No yaw-rate command, no mode, no state."""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class PDHeadingController(Fmi2Slave):
    author = "parafoil-cosim tests"
    description = "PD heading controller delta_a = K_p (psi_cmd - psi_p) - K_d r_p"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.K_p = 0.4
        self.K_d = 0.1
        self.delta_a_max = 0.24
        self.psi_cmd = 0.0
        self.psi_p = 0.0
        self.r_p = 0.0
        self.delta_a = 0.0
        for name in ("K_p", "K_d", "delta_a_max"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))
        for name in ("psi_cmd", "psi_p", "r_p"):
            self.register_variable(Real(name, causality=Fmi2Causality.input))
        self.register_variable(Real("delta_a", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        u = self.K_p * (self.psi_cmd - self.psi_p) - self.K_d * self.r_p
        self.delta_a = max(-self.delta_a_max, min(self.delta_a_max, u))
        return True
