# What MicroPython has and CPython has not: const(), the code emitters, and the
# names of viper's types.
# MicroPython's compiler reads the decorator @micropython.native by its name, so
# under MicroPython this module only re-exports the real module; under CPython
# the decorators do nothing and const() is the identity.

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


# viper's pointer types are names its compiler reads in annotations; CPython
# evaluates annotations, so the names must exist (MicroPython ignores them)
ptr8 = ptr16 = object

__all__ = ["const", "micropython", "ptr8", "ptr16"]
