format: tagloc_map/1
family: tagStandard41h12
world_frame: map
reference_tag: 2114
tags:
  - &t {id: 2114, size: 0.5, position: &p {x: 0.0, y: 0.0, z: 0.0}, orientation: &q {x: 0.0, y: 0.0, z: 0.0, w: 1.0}}
  - {id: 1, size: 0.5, position: *p, orientation: *q, colour: red}
edges:
  - {parent: 2114, child: 1, frames: 5, position: *p, orientation: *q}
