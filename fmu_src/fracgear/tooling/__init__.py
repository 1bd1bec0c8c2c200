"""Tools around the library and the FMUs, never bundled into an FMU: the `fracgear` command (`cli`), the
paper's figures (`paper`), parameter studies (`sweep`), the drive–gear–load system files (`system`),
the native FMU's build (`native_build`) and one FMU driven through fmpy (`fmpy_driver`)."""
