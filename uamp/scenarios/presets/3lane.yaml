# 3-lane straight highway of the paper's main table; fields override uamp.config defaults.
description: "3-lane straight highway, balanced HDV styles, medium density"
scenario:
  lanes: 3
