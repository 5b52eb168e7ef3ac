<library path="lib/libtagloc_registration_nodelet">
  <class name="tagloc_registration/RegistrationNodelet" type="tagloc::RegistrationNodelet"
         base_class_type="nodelet::Nodelet">
    <description>
      tagloc registration: registers AprilTag pairs by service call (~register_pair), keeps the tag map
      (Eq. 3/4 plus a pose graph over loops), broadcasts world_frame -> tag_id tf and ~markers, saves the map atomically.
    </description>
  </class>
</library>
