"""Thin script: Brax PPO on a preset (same as `mjnav train --algo ppo`). Example:

python train/train_ppo.py --preset smoke --out runs/smoke
"""

import sys

from mjnav.cli import main

if __name__ == "__main__":
    sys.exit(main(["train", "--algo", "ppo", *sys.argv[1:]]))
