# tagloc map: poses of tag frames in the world frame. Lengths in metres.
format: tagloc_map/1
family: tag36h11
world_frame: map
reference_tag: 0
tags:
  - {id: 0, size: 0.224, position: {x: 0.0, y: 0.0, z: 0.0}, orientation: {x: 0.0, y: 0.0, z: 0.0, w: 1.0}}
  - {id: 7, size: 0.15, position: {x: -1.25, y: 0.5, z: 2.0}, orientation: {x: 0.5, y: -0.5, z: 0.5, w: 0.5}}
  - {id: 586, size: 0.3, position: {x: 1e-3, y: -4.5, z: 0.25}, orientation: {x: 0.0, y: 1.0, z: 0.0, w: 0.0}}
edges:
  - {parent: 0, child: 7, frames: 30, position: {x: -1.25, y: 0.5, z: 2.0}, orientation: {x: 0.5, y: -0.5, z: 0.5, w: 0.5}, translation_std: 0.0012, rotation_std: 0.0021}
  - {parent: 7, child: 586, frames: 3, position: {x: 1.0, y: 1.0, z: 1.0}, orientation: {x: 0.0, y: 0.0, z: 0.0, w: 1.0}, translation_std: 0.0, rotation_std: 0.0}
