<?xml version="1.0"?>
<conf>
  <ecm>
    <range>
      <tracking>10</tracking>
    </range>
  </ecm>
  <camera>
    <u0>320.5</u0>
    <v0>240.25</v0>
    <px>800</px>
    <py>790</py>
  </camera>
</conf>
