"""FMI adapter shared by every FMU of the project (no physics here).

- :mod:`.variables`: the variable record :class:`Var`, unit tables, variables from parameter metadata;
- :mod:`.spec`: :class:`ModelSpec` (what the slave needs of a model) and its :class:`Settings`;
- :mod:`.gear`: the gear's spec :data:`GEAR`; :mod:`.machines`: :data:`DRIVE` and :data:`LOAD`;
- :mod:`.bindings`: what differs between FMI 2.0 and 3.0 (:data:`FMI2`, :data:`FMI3`);
- :mod:`.model_description`: the modelDescription.xml writer (also of the native FMU);
- :mod:`.state_codec`: exact, pickle-free FMU state bytes;
- :mod:`.slave`: the table-driven slave base :class:`Slave` with its lifecycle;
- :mod:`.pythonfmu_compat`: the workarounds for pythonfmu's defects.

The slave scripts in ``fmu_src/`` combine :class:`Slave` with pythonfmu's base class and name a
spec and a binding; each imports only the modules its model needs. See docs/architecture.md and
docs/fmu.md.
"""
