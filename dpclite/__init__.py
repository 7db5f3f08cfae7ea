"""dpclite: a from-first-principles re-implementation of DPC-Net (Peretroukhin & Kelly, RA-L 2018).

Each module holds one concept and names the chapter (notebook) that explains it.
"""

__version__ = "0.1.0"
