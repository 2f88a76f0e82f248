# 4-lane straight highway of the paper's main table; fields override uamp.config defaults.
description: "4-lane straight highway, balanced HDV styles, medium density"
scenario:
  lanes: 4
