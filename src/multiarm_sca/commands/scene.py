"""``multiarm-sca scene``: inspect scenes."""

from __future__ import annotations

import argparse

from multiarm_sca.commands.arguments import positive_float


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scene", help="inspect scenes (arms, joints, limits, pairs, fingerprint)")
    ssub = p.add_subparsers(dest="scene_command", metavar="ACTION", required=True)
    show = ssub.add_parser(
        "show",
        help="print arms, joints, limits, collision pairs, feature size and fingerprint",
        description="Print a scene: a built-in name (panda-pair, baxter, panda-trio) "
        "or a scene TOML file.",
    )
    show.add_argument("scene", metavar="NAME|FILE", help="built-in scene name or scene TOML path")
    show.set_defaults(func=_show)
    lst = ssub.add_parser("list", help="list the built-in scenes")
    lst.set_defaults(func=_list)
    init = ssub.add_parser(
        "init",
        help="write a scene TOML from one or more URDFs (arms detected; place the bases)",
        description="Write a scene TOML from URDF (or .xacro) files: one robot per file, one "
        "arm per serial chain found (several for a dual-arm URDF), with joints, task frame and "
        "key-point frames proposed, and bases 1 m apart along x as placeholders. Edit the "
        "placements (xyz, rpy), then check it with `multiarm-sca scene show FILE`.",
    )
    init.add_argument("urdf", nargs="+", metavar="URDF", help="URDF or .xacro file, or erd:PATH")
    init.add_argument("--out", required=True, help="scene TOML to write (not overwritten)")
    init.add_argument("--name", help="scene name (default: the output file's stem)")
    init.add_argument(
        "--spacing", type=positive_float, default=1.0, help="base spacing along x [m] (default 1.0)"
    )
    init.add_argument(
        "--xacro-arg",
        action="append",
        default=[],
        metavar="NAME:=VALUE",
        help="argument of the .xacro files (repeatable)",
    )
    init.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    init.set_defaults(func=_init)


def _show(args: argparse.Namespace) -> int:
    from multiarm_sca.scene import load_scene

    print(load_scene(args.scene).describe())
    return 0


def _list(args: argparse.Namespace) -> int:
    from multiarm_sca.scene import builtin_scenes

    for name in builtin_scenes():
        print(name)
    return 0


def _init(args: argparse.Namespace) -> int:
    from pathlib import Path

    from multiarm_sca.files import write_text
    from multiarm_sca.outputs import check_output_file
    from multiarm_sca.scene import SceneError
    from multiarm_sca.scene.init import init_scene
    from multiarm_sca.scene.paths import resolve_path

    out = check_output_file(args.out, "--out")
    if out.exists() and out.stat().st_size > 0 and not args.force:  # an empty file: replaced
        raise SceneError(f"{out} exists; pass --force to overwrite it")
    xacro_args = {}
    for item in args.xacro_arg:
        name, sep, value = item.partition(":=")
        if not sep or not name:
            raise SceneError(f"--xacro-arg must be NAME:=VALUE, got {item!r}")
        xacro_args[name] = value
    urdfs = [resolve_path(u, Path.cwd()) for u in args.urdf]
    text = init_scene(urdfs, args.name or out.stem, args.spacing, xacro_args)
    write_text(out, text)
    print(f"wrote {out}: place the bases (xyz, rpy), then `multiarm-sca scene show {out}`")
    return 0
