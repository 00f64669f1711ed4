<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-18T04:57:44.550633+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="n.nod.xml"/>
        <edge-files value="n.edg.xml"/>
    </input>

    <output>
        <output-file value="n.net.xml"/>
    </output>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="0.00,0.00,200.00,300.00" origBoundary="0.00,0.00,200.00,300.00" projParameter="!"/>

    <edge id=":j_0" function="internal">
        <lane id=":j_0_0" index="0" speed="7.66" length="12.90" shape="200.00,-8.00 203.50,-7.50 206.00,-6.00 207.50,-3.50 208.00,0.00"/>
        <lane id=":j_0_1" index="1" speed="6.08" length="7.74" shape="200.00,-4.80 202.10,-4.50 203.60,-3.60 204.50,-2.10 204.80,0.00"/>
        <lane id=":j_0_2" index="2" speed="3.90" length="2.58" shape="200.00,-1.60 200.70,-1.50 201.20,-1.20 201.50,-0.70 201.60,0.00"/>
    </edge>

    <edge id="e1" from="a" to="j" priority="-1">
        <lane id="e1_0" index="0" speed="15.00" length="200.00" shape="0.00,-8.00 200.00,-8.00"/>
        <lane id="e1_1" index="1" speed="15.00" length="200.00" shape="0.00,-4.80 200.00,-4.80"/>
        <lane id="e1_2" index="2" speed="15.00" length="200.00" shape="0.00,-1.60 200.00,-1.60"/>
    </edge>
    <edge id="e2" from="j" to="b" priority="-1">
        <lane id="e2_0" index="0" speed="15.00" length="300.00" shape="208.00,0.00 208.00,300.00"/>
        <lane id="e2_1" index="1" speed="15.00" length="300.00" shape="204.80,0.00 204.80,300.00"/>
        <lane id="e2_2" index="2" speed="15.00" length="300.00" shape="201.60,0.00 201.60,300.00"/>
    </edge>

    <junction id="a" type="dead_end" x="0.00" y="0.00" incLanes="" intLanes="" shape="0.00,0.00 0.00,-9.60"/>
    <junction id="b" type="dead_end" x="200.00" y="300.00" incLanes="e2_0 e2_1 e2_2" intLanes="" shape="209.60,300.00 200.00,300.00"/>
    <junction id="j" type="priority" x="200.00" y="0.00" incLanes="e1_0 e1_1 e1_2" intLanes=":j_0_0 :j_0_1 :j_0_2" shape="200.00,0.00 209.60,0.00 209.33,-2.93 208.53,-5.33 207.20,-7.20 205.33,-8.53 202.93,-9.33 200.00,-9.60" radius="20.00">
        <request index="0" response="000" foes="000" cont="0"/>
        <request index="1" response="000" foes="000" cont="0"/>
        <request index="2" response="000" foes="000" cont="0"/>
    </junction>

    <connection from="e1" to="e2" fromLane="0" toLane="0" via=":j_0_0" dir="l" state="M"/>
    <connection from="e1" to="e2" fromLane="1" toLane="1" via=":j_0_1" dir="l" state="M"/>
    <connection from="e1" to="e2" fromLane="2" toLane="2" via=":j_0_2" dir="l" state="M"/>

    <connection from=":j_0" to="e2" fromLane="0" toLane="0" dir="l" state="M"/>
    <connection from=":j_0" to="e2" fromLane="1" toLane="1" dir="l" state="M"/>
    <connection from=":j_0" to="e2" fromLane="2" toLane="2" dir="l" state="M"/>

</net>
