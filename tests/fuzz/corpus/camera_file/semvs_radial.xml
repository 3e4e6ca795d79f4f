<?xml version="1.0"?>
<root>
  <!--This file stores intrinsic camera parameters used
   in the vpCameraParameters Class of ViSP available
   at https://visp.inria.fr/download/ .
   It can be read with the parse method of
   the vpXmlParserCamera class.-->
  <camera>
    <!--Name of the camera-->
    <name>semvs</name>
    <!--Size of the image on which camera calibration was performed-->
    <image_width>640</image_width>
    <image_height>480</image_height>
    <!--Intrinsic camera parameters computed for each projection model-->
    <model>
      <!--Projection model type-->
      <type>perspectiveProjWithoutDistortion</type>
      <!--Pixel ratio-->
      <px>552.477</px>
      <py>544.807</py>
      <!--Principal point-->
      <u0>308.732</u0>
      <v0>245.815</v0>
    </model>
    <model>
      <!--Projection model type-->
      <type>perspectiveProjWithDistortion</type>
      <!--Pixel ratio-->
      <px>552.1</px>
      <py>544.5</py>
      <!--Principal point-->
      <u0>308.9</u0>
      <v0>245.6</v0>
      <!--Undistorted to distorted distortion parameter-->
      <kud>-0.0223</kud>
      <!--Distorted to undistorted distortion parameter-->
      <kdu>0.0224</kdu>
    </model>
  </camera>
</root>
