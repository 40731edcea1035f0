"""`vmlab convert` and the Mitsuba XML flags of `vmlab render` (--strict, -D NAME=VALUE)."""

import sys

from ..errors import VmlabError


def add_xml_flags(p):
    p.add_argument(
        "--strict",
        action="store_true",
        help="Mitsuba XML: every warning (an unsupported plugin or "
        "parameter substituted or dropped) is an error",
    )
    p.add_argument(
        "-D",
        dest="define",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="Mitsuba XML: set the scene's parameter $NAME (overrides its <default>); repeatable",
    )


def defines(args):
    out = {}
    for d in args.define or []:
        name, eq, value = d.partition("=")
        if not eq or not name.strip():
            raise VmlabError(f"-D: expected NAME=VALUE, got {d!r}")
        out[name.strip()] = value
    return out


def scene_argument(args):
    """--scene as RenderSettings takes it: the name or path, or (with -D / --strict on an XML scene)
    the Scene loaded with them (its source then names the parameters, so that a Dask worker gets the
    loaded scene, not the file without them)."""
    d = defines(args)
    if not d and not getattr(args, "strict", False):
        return args.scene
    from . import load_scene, resolve_scene_path

    path = resolve_scene_path(args.scene)
    if not path.lower().endswith(".xml"):
        raise VmlabError(f"-D / --strict: for Mitsuba XML scenes; {path} is a TOML scene")
    scene = load_scene(path, defines=d, strict=args.strict)
    if d:
        scene.source = f"{path} " + " ".join(f"-D {k}={v}" for k, v in sorted(d.items()))
    return scene


def _convert(args):
    from .mitsuba_toml import convert

    if not args.scene.lower().endswith(".xml"):
        raise VmlabError(f"convert: expected a Mitsuba .xml scene, got {args.scene}")
    if not args.out.lower().endswith(".toml"):
        raise VmlabError(f"--out: expected a .toml path, got {args.out}")
    warnings = convert(args.scene, args.out, defines(args), args.strict)
    for w in warnings:
        print(f"vmlab: warning: {w}", file=sys.stderr)
    print(f"{args.out}: written ({len(warnings)} warnings)")
    return 0


def register(sub):
    c = sub.add_parser(
        "convert", help="write a Mitsuba XML scene as the equivalent vmlab TOML scene"
    )
    c.add_argument("scene", metavar="SCENE.xml")
    c.add_argument(
        "--out",
        required=True,
        metavar="SCENE.toml",
        help="the TOML file (a serialized mesh is written beside it as a PLY file)",
    )
    add_xml_flags(c)
    c.set_defaults(func=_convert)


__all__ = ["add_xml_flags", "defines", "register", "scene_argument"]
