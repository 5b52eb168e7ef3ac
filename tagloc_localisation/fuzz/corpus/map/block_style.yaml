# tagloc map: poses of tag frames in the world frame. Lengths in metres.
format: tagloc_map/1
family: tag36h11
world_frame: map
reference_tag: 0
tags:
  - id: 0
    size: 0.224
    position: {x: 0.0, y: 0.0, z: 0.0}
    orientation: {x: 0.0, y: 0.0, z: 0.0, w: 1.0}
  - id: 1
    size: 0.224
    position: {x: 1.0, y: 2.0, z: 3.0}
    orientation: {x: 0.0, y: 0.0, z: 0.7071067811865476, w: 0.7071067811865476}
gravity: {x: 0.0, y: 0.0, z: -1.0}
edges:
  - {parent: 0, child: 1, frames: 30, position: {x: 1.0, y: 2.0, z: 3.0}, orientation: {x: 0, y: 0, z: 0.7071067811865476, w: 0.7071067811865476}}
