"""Trivial FMI 2.0 slave for benchmarks/bench_fmu.py: the GearTransmission inputs and outputs, no work."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Real

INPUTS = ("tau_in", "tau_mid", "tau_out")
OUTPUTS = ("theta_in", "theta_mid", "theta_out", "omega_in", "omega_mid", "omega_out",
           "delta_1", "delta_2", "F_mesh_1", "F_mesh_2")


class FracgearBenchTrivial(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name in INPUTS:
            setattr(self, name, 0.0)
            self.register_variable(Real(name, causality=Fmi2Causality.input))
        for name in OUTPUTS:
            setattr(self, name, 0.0)
            self.register_variable(Real(name, causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        return True
