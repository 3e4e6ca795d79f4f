<?xml version="1.0"?>
<root>
  <camera>
    <name>semvs</name>
    <image_width>1024</image_width>
    <image_height>768</image_height>
    <model>
      <type>perspectiveProjWithoutDistortion</type>
      <px>269100</px>
      <py>269100</py>
      <u0>512</u0>
      <v0>384</v0>
    </model>
  </camera>
</root>
