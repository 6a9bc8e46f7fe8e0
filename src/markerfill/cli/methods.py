"""``markerfill methods``: the registered fill methods, one line each."""

from __future__ import annotations

HELP = "list the fill methods"


def add_arguments(parser) -> None:
    parser.add_argument("--params", action="store_true",
                        help="also list each method's parameters (defaults, allowed values) and edge policy")


def run(args, env) -> int:
    from ..methods import available_methods

    methods = available_methods()
    width = max(len(n) for n in methods)
    for name, cls in methods.items():
        learns = "  [learns from --train]" if cls.uses_training else ""
        env.print(f"{name:<{width}}  {cls.summary}{learns}")
        if args.params:
            env.print(f"{'':<{width}}    default --edge: {cls.default_edge}")
            defaults = cls().get_params()
            for key, value in defaults.items():
                rule = cls.parameter_constraints.get(key, "")
                env.print(f"{'':<{width}}    --option {key}={value!r}  {rule}")
    return 0
