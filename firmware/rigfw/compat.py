# What MicroPython has and CPython has not: const(), the code emitters, and the
# names of viper's types.
# MicroPython's compiler reads the decorator @micropython.native by its name, so
# under MicroPython this module only re-exports the real module; under CPython
# the decorators do nothing and const() is the identity.

import gc
import sys

try:
    import micropython
    from micropython import const
except ImportError:  # CPython

    class micropython:
        @staticmethod
        def native(f):
            return f

        @staticmethod
        def viper(f):
            return f

        @staticmethod
        def kbd_intr(c):
            return None

    def const(x):
        return x


# A collection of MicroPython's heap; under CPython nothing: its reference
# counts free a float when the last name for it goes, and a full collection of
# its own (milliseconds) is not what the loop's slack is for.
collect_garbage = gc.collect if sys.implementation.name == "micropython" else (lambda: None)

# viper's pointer types are names its compiler reads in annotations; CPython
# evaluates annotations, so the names must exist (MicroPython ignores them)
ptr8 = ptr16 = object

__all__ = ["collect_garbage", "const", "micropython", "ptr8", "ptr16"]
