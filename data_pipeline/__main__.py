"""``python -m data_pipeline [source=dexycb source.root=...] [force=true] [strict=true]``"""

import hydra

from data_pipeline.build import build_human_motion
from trackrl.stage import CONF_DIR, user_errors


@hydra.main(config_path=str(CONF_DIR), config_name="data_pipeline", version_base="1.3")
def main(cfg) -> None:
    with user_errors():
        build_human_motion(cfg)


if __name__ == "__main__":
    main()
