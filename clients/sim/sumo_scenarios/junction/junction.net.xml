<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-18T11:29:04.387907+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="junction.nod.xml"/>
        <edge-files value="junction.edg.xml"/>
    </input>

    <output>
        <output-file value="junction.net.xml"/>
    </output>

    <junctions>
        <no-turnarounds value="true"/>
    </junctions>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="160.00,120.00" convBoundary="0.00,0.00,320.00,180.00" origBoundary="-160.00,-120.00,160.00,60.00" projParameter="!"/>

    <edge id=":centre_0" function="internal">
        <lane id=":centre_0_0" index="0" speed="6.51" length="9.03" shape="167.20,121.60 164.75,121.95 163.00,123.00 161.95,124.75 161.60,127.20"/>
    </edge>
    <edge id=":centre_1" function="internal">
        <lane id=":centre_1_0" index="0" speed="14.00" length="11.20" shape="167.20,121.60 156.00,121.60"/>
    </edge>
    <edge id=":centre_2" function="internal">
        <lane id=":centre_2_0" index="0" speed="6.51" length="9.03" shape="161.60,112.80 161.95,115.25 163.00,117.00 164.75,118.05 167.20,118.40"/>
    </edge>
    <edge id=":centre_3" function="internal">
        <lane id=":centre_3_0" index="0" speed="12.00" length="14.40" shape="161.60,112.80 161.60,127.20"/>
    </edge>
    <edge id=":centre_4" function="internal">
        <lane id=":centre_4_0" index="0" speed="7.33" length="11.73" shape="161.60,112.80 161.25,116.65 160.20,119.40 158.45,121.05 156.00,121.60"/>
    </edge>
    <edge id=":centre_5" function="internal">
        <lane id=":centre_5_0" index="0" speed="14.00" length="11.20" shape="156.00,118.40 167.20,118.40"/>
    </edge>
    <edge id=":centre_6" function="internal">
        <lane id=":centre_6_0" index="0" speed="7.33" length="2.51" shape="156.00,118.40 158.45,118.95"/>
    </edge>
    <edge id=":centre_7" function="internal">
        <lane id=":centre_7_0" index="0" speed="7.33" length="9.21" shape="158.45,118.95 160.20,120.60 161.25,123.35 161.60,127.20"/>
    </edge>

    <edge id="east-in" from="east" to="centre" priority="2">
        <lane id="east-in_0" index="0" speed="14.00" length="152.80" shape="320.00,121.60 167.20,121.60"/>
    </edge>
    <edge id="east-out" from="centre" to="east" priority="2">
        <lane id="east-out_0" index="0" speed="14.00" length="152.80" shape="167.20,118.40 320.00,118.40"/>
    </edge>
    <edge id="minor-in" from="south" to="centre" priority="1">
        <lane id="minor-in_0" index="0" speed="12.00" length="112.80" shape="161.60,0.00 161.60,112.80"/>
    </edge>
    <edge id="minor-out" from="centre" to="north" priority="1">
        <lane id="minor-out_0" index="0" speed="12.00" length="52.80" shape="161.60,127.20 161.60,180.00"/>
    </edge>
    <edge id="west-in" from="west" to="centre" priority="2">
        <lane id="west-in_0" index="0" speed="14.00" length="156.00" shape="-0.00,118.40 156.00,118.40"/>
    </edge>
    <edge id="west-out" from="centre" to="west" priority="2">
        <lane id="west-out_0" index="0" speed="14.00" length="156.00" shape="156.00,121.60 -0.00,121.60"/>
    </edge>

    <junction id="centre" type="priority" x="160.00" y="120.00" incLanes="east-in_0 minor-in_0 west-in_0" intLanes=":centre_0_0 :centre_1_0 :centre_2_0 :centre_3_0 :centre_4_0 :centre_5_0 :centre_7_0" shape="160.00,127.20 163.20,127.20 163.64,124.98 164.20,124.20 164.98,123.64 165.98,123.31 167.20,123.20 167.20,116.80 164.98,116.36 164.20,115.80 163.64,115.02 163.31,114.02 163.20,112.80 160.00,112.80 159.56,115.02 159.00,115.80 158.22,116.36 157.22,116.69 156.00,116.80 156.00,123.20 158.22,123.64 159.00,124.20 159.56,124.98 159.89,125.98">
        <request index="0" response="0000000" foes="1001000" cont="0"/>
        <request index="1" response="0000000" foes="1011000" cont="0"/>
        <request index="2" response="0100000" foes="0100000" cont="0"/>
        <request index="3" response="1100011" foes="1100011" cont="0"/>
        <request index="4" response="1100010" foes="1100010" cont="0"/>
        <request index="5" response="0000000" foes="0011100" cont="0"/>
        <request index="6" response="0000011" foes="0011011" cont="1"/>
    </junction>
    <junction id="east" type="dead_end" x="320.00" y="120.00" incLanes="east-out_0" intLanes="" shape="320.00,120.00 320.00,116.80 320.00,120.00"/>
    <junction id="north" type="dead_end" x="160.00" y="180.00" incLanes="minor-out_0" intLanes="" shape="163.20,180.00 160.00,180.00"/>
    <junction id="south" type="dead_end" x="160.00" y="0.00" incLanes="" intLanes="" shape="160.00,0.00 163.20,0.00"/>
    <junction id="west" type="dead_end" x="0.00" y="120.00" incLanes="west-out_0" intLanes="" shape="-0.00,120.00 -0.00,123.20 -0.00,120.00"/>

    <junction id=":centre_7_0" type="internal" x="158.45" y="118.95" incLanes=":centre_6_0 east-in_0" intLanes=":centre_0_0 :centre_1_0 :centre_3_0 :centre_4_0"/>

    <connection from="east-in" to="minor-out" fromLane="0" toLane="0" via=":centre_0_0" dir="r" state="M"/>
    <connection from="east-in" to="west-out" fromLane="0" toLane="0" via=":centre_1_0" dir="s" state="M"/>
    <connection from="minor-in" to="east-out" fromLane="0" toLane="0" via=":centre_2_0" dir="r" state="m"/>
    <connection from="minor-in" to="minor-out" fromLane="0" toLane="0" via=":centre_3_0" dir="s" state="m"/>
    <connection from="minor-in" to="west-out" fromLane="0" toLane="0" via=":centre_4_0" dir="l" state="m"/>
    <connection from="west-in" to="east-out" fromLane="0" toLane="0" via=":centre_5_0" dir="s" state="M"/>
    <connection from="west-in" to="minor-out" fromLane="0" toLane="0" via=":centre_6_0" dir="l" state="m"/>

    <connection from=":centre_0" to="minor-out" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":centre_1" to="west-out" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":centre_2" to="east-out" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":centre_3" to="minor-out" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":centre_4" to="west-out" fromLane="0" toLane="0" dir="l" state="M"/>
    <connection from=":centre_5" to="east-out" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":centre_6" to="minor-out" fromLane="0" toLane="0" via=":centre_7_0" dir="l" state="m"/>
    <connection from=":centre_7" to="minor-out" fromLane="0" toLane="0" dir="l" state="M"/>

</net>
