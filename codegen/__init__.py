"""C code generation for the observer and controller (standalone C99, CasADi kernels).

Not implemented yet: see the project's issues.
"""
