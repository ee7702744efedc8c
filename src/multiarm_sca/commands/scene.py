"""``multiarm-sca scene``: inspect scenes."""

from __future__ import annotations

import argparse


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


def _show(args: argparse.Namespace) -> int:
    from multiarm_sca.scene import load_scene

    print(load_scene(args.scene).describe())
    return 0


def _list(args: argparse.Namespace) -> int:
    from multiarm_sca.scene import builtin_scenes

    for name in builtin_scenes():
        print(name)
    return 0
