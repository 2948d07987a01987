"""``python -m atlas_mpc.profilegen [--out DIR]``: regenerate the bundled profiles."""

from __future__ import annotations

import argparse

from atlas_mpc.profilegen import synthetic
from atlas_mpc.profiles import PROFILE_DIR


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default=str(PROFILE_DIR), help="output directory")
    args = parser.parse_args()
    for p in synthetic.write_all(args.out):
        print(p)


if __name__ == "__main__":
    main()
