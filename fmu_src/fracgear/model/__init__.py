"""The physics, without stepping: the gear train (`train`), the meshes' own excitation (`mesh`) and the
drive and load machines (`machines`). Each module is imported on its own: the machines need only
`math`, the train needs scipy."""
