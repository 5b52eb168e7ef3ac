format: tagloc_map/1
family: tag16h5
world_frame: "world frame"
reference_tag: 29
tags: [{id: 29, size: 0.1, position: {x: 0, y: 0, z: 0}, orientation: {x: 0, y: 0, z: 0, w: 1}}, {id: 3, size: 0.1, position: {x: 0.5, y: 0, z: 0}, orientation: {x: 0, y: 0, z: 1, w: 0}}]
edges: []
