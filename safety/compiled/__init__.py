"""The safety filter's step as compiled C: one call a step in place of the Python step's
dozens of NumPy and CasADi calls, with the same numbers.

* :mod:`safety.compiled.build`: generates the problem's CasADi functions and constants as C
  and compiles them with the hand-written driver (``safety/csrc``) and DAQP into one cached
  shared library;
* :mod:`safety.compiled.binding`: the ctypes binding of that library's API
  (``safety/csrc/auv_filter.h``);
* :mod:`safety.compiled.controller`: :class:`~safety.compiled.controller.CompiledController`,
  a drop-in :class:`~safety.controller.SafetyController`, and
  :func:`~safety.compiled.controller.make_controller`, the switch ``MPCConfig.step`` drives.

This package imports nothing at its top, so that :mod:`safety.filter` can use it without an
import circle.
"""
