<library path="lib/libtagloc_localisation_nodelet">
  <class name="tagloc_localisation/LocalisationNodelet" type="tagloc::LocalisationNodelet" base_class_type="nodelet::Nodelet">
    <description>
      tagloc localisation: vehicle pose in the world frame from the AprilTags of a map (fused or best_tag estimator),
      static tf of every map tag, ~pose with covariance, ~path, ~detections, ~reload_map, diagnostics.
    </description>
  </class>
</library>
