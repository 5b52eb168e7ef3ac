format: tagloc_map/1
family: tag36h11
world_frame: map
reference_tag: 0
tags:
  - {id: 0, size: .nan, position: {x: 0, y: 0, z: 0}, orientation: {x: 0, y: 0, z: 0, w: 0}}
  - {id: 0, size: -1}
