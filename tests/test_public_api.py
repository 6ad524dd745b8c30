"""The public API (the names switch_casadi exports) is typed: py.typed ships, and every signature is annotated."""

import inspect
from importlib import resources

import switch_casadi

# the integrator's stepping calls (run, locate, chunks) take the solver's raw vectors; simulate() and the
# closed-loop harness are their users, so they are not the surface a script types against
STEPPING = {"run", "locate", "chunks"}


def test_the_package_says_it_is_typed():
    assert resources.files("switch_casadi").joinpath("py.typed").is_file()
    assert resources.files("switch_casadi_controllers").joinpath("py.typed").is_file()


def test_every_public_signature_is_annotated():
    unannotated = []
    for name in switch_casadi.__all__:
        obj = getattr(switch_casadi, name)
        if isinstance(obj, type) and issubclass(obj, BaseException):
            continue                                   # the errors take a message
        functions = [obj] if inspect.isfunction(obj) else [obj.__init__, *(
            member for member_name, member in vars(obj).items()
            if not member_name.startswith("_") and member_name not in STEPPING and inspect.isfunction(member))]
        for fn in functions:
            sig = inspect.signature(fn)
            variadic = (inspect.Parameter.VAR_KEYWORD, inspect.Parameter.VAR_POSITIONAL)
            missing = [p for p, par in sig.parameters.items() if p not in ("self", "cls")
                       and par.annotation is inspect.Parameter.empty and par.kind not in variadic]
            if missing:
                unannotated.append(f"{name}.{fn.__name__}({', '.join(missing)})")
    assert not unannotated, unannotated
