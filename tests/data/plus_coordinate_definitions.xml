<PlusConfiguration version="2.1">
  <!--
    Excerpt for endolab's tests: the CoordinateDefinitions of the example configuration file
    PlusDeviceSet_Server_Sim_NwirePhantom.xml, as printed in PLUS's documentation,
    docs/algorithms/AlgorithmVolumeReconstruction.md of https://github.com/PlusToolkit/PlusLib
    (commit b1dd43a18c9d56839c5b3d09b81f46eea618ee0e); the device set (DataCollection and
    PlusOpenIGTLinkServer) is left out. PLUS is distributed under its BSD-style licence
    (License.txt of PlusLib: "Plus Contribution and Software License Agreement", version 1.0);
    copyright the PLUS developers (Laboratory for Percutaneous Surgery, Queen's University).
    PLUS's convention (docs/CoordinateSystemDefinitions.md): From="A" To="B" maps coordinates in
    A to coordinates in B, by multiplication from the left.
  -->
  <CoordinateDefinitions>
    <Transform From="Image" To="TransducerOriginPixel"
      Matrix="
        1 0 0 -410
        0 1 0 5
        0 0 1 0
        0 0 0 1"
      Date="2011.12.06 17:57:00" />
    <Transform From="Phantom" To="Reference"
      Matrix="
        0.00898765 -0.0136951 -0.999866 9.59137
        0.0246163 -0.9996 0.0139127 36.0012
        -0.999657 -0.024738 -0.00864693 87.8909
        0 0 0 1"
      Error="0.404711" Date="012712_152104" />
    <Transform From="StylusTip" To="Stylus"
      Matrix="
        1 0 0 203.772
        0 1 0 -12.283
        0 0 1 1.17469
        0 0 0 1"
      Error="0.582721" Date="012712_152030" />
    <Transform From="Image" To="Probe"
      Matrix="
        0     0.08    0     11
        -0.08 0       0     50
        0     0       0.08  0
        0     0       0     1"
      Error="0.582721" Date="012712_152030" />
  </CoordinateDefinitions>
</PlusConfiguration>
