"""Screenshots of rwmu's rerun recordings in a headless viewer, to look at what a user sees.

Spawns ``rerun`` headless (it renders on the CPU with Mesa's lavapipe: ``apt-get install mesa-vulkan-drivers``),
opens each recording, and saves the whole window plus every view (``rerun.experimental.ViewerClient``, whose API
rerun marks experimental) as PNG under ``--out``::

    rwmu-viz dataset demo-real@v1 --episode 0 --save demo.rrd
    python scripts/screenshots.py demo.rrd --out shots/
"""

from __future__ import annotations

import argparse
import os
import re
import time
from pathlib import Path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recordings", nargs="+", type=Path, help=".rrd files")
    p.add_argument("--out", type=Path, required=True, help="folder for the PNG files")
    p.add_argument("--port", type=int, default=9877, help="port of the spawned viewer (default: %(default)s)")
    p.add_argument("--settle-s", type=float, default=4.0, help="seconds to let the viewer load and draw "
                                                              "(default: %(default)s)")
    p.add_argument("--tabs", action="store_true", help="also the window once per tab of every tab container "
                                                      "(default: the tabs in front only)")
    p.add_argument("--views", action="store_true", help="also one PNG per view in front (default: the window only)")
    args = p.parse_args()
    os.environ.setdefault("XDG_RUNTIME_DIR", "/tmp")
    from rerun.experimental import ViewerClient

    args.out.mkdir(parents=True, exist_ok=True)
    client = ViewerClient.spawn(headless=True, port=args.port, hide_welcome_screen=True)
    try:
        for rrd in args.recordings:
            opened = client.open(str(rrd.resolve()))
            time.sleep(args.settle_s)
            stem = rrd.stem
            client.save_screenshot(str((args.out / f"{stem}.png").resolve()))
            print(f"{args.out / (stem + '.png')}")
            if args.tabs:
                _each_tab(client, args.out / stem, args.settle_s)
            if args.views:
                for view in client.get_state().views:
                    name = re.sub(r"[^a-z0-9]+", "-", view.name.lower()).strip("-")
                    path = args.out / f"{stem}.{name}.png"
                    try:
                        client.save_screenshot(str(path.resolve()), view_id=view.view_id)
                        print(f"  {path}")
                    except ConnectionError:  # a view in a tab that is not in front has no picture
                        print(f"  {view.name}: not drawn (in a tab behind another)")
            client.close(store_ids=list(opened.store_ids))
    finally:
        client.quit()


def _each_tab(client, stem: Path, settle_s: float) -> None:
    """Bring each tab of each ``Tabs`` container to the front in turn (the blueprint's ``active_tab``) and save the
    window; views behind a tab are not drawn, so this is the only way to see them."""
    import copy

    bp = client.get_blueprint().blueprint
    names = {k: (v.get("ContainerBlueprint") or v.get("ViewBlueprint") or {}).get("display_name", k.rsplit("/")[-1])
             for k, v in bp.items()}
    for key, entry in bp.items():
        box = entry.get("ContainerBlueprint", {})
        if box.get("container_kind") != "Tabs":
            continue
        for tab in box["contents"]:
            edited = copy.deepcopy(bp)
            edited[key]["ContainerBlueprint"]["active_tab"] = tab
            client.set_blueprint(edited, of="recording")
            time.sleep(settle_s / 2)
            name = re.sub(r"[^a-z0-9]+", "-", str(names.get(tab, tab)).lower()).strip("-")[:40]
            path = stem.with_name(f"{stem.name}.tab-{name}.png")
            client.save_screenshot(str(path.resolve()))
            print(f"  {path}")
    client.set_blueprint(bp, of="recording")


if __name__ == "__main__":
    main()
