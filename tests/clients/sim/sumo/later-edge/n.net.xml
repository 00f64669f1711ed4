<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-18T04:54:52.718911+00:00 by Eclipse SUMO netconvert 1.28.0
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

    <location netOffset="0.00,0.00" convBoundary="0.00,0.00,300.00,0.00" origBoundary="0.00,0.00,300.00,0.00" projParameter="!"/>

    <edge id=":b_0" function="internal">
        <lane id=":b_0_0" index="0" speed="20.00" length="0.10" shape="100.00,-1.60 100.00,-1.60"/>
    </edge>

    <edge id="e1" from="a" to="b" priority="-1">
        <lane id="e1_0" index="0" speed="20.00" length="100.00" shape="0.00,-1.60 100.00,-1.60"/>
    </edge>
    <edge id="e2" from="b" to="c" priority="-1">
        <lane id="e2_0" index="0" speed="20.00" length="200.00" shape="100.00,-1.60 300.00,-1.60"/>
    </edge>

    <junction id="a" type="dead_end" x="0.00" y="0.00" incLanes="" intLanes="" shape="0.00,0.00 0.00,-3.20"/>
    <junction id="b" type="priority" x="100.00" y="0.00" incLanes="e1_0" intLanes=":b_0_0" shape="100.00,0.00 100.00,-3.20 100.00,0.00">
        <request index="0" response="0" foes="0" cont="0"/>
    </junction>
    <junction id="c" type="dead_end" x="300.00" y="0.00" incLanes="e2_0" intLanes="" shape="300.00,-3.20 300.00,0.00"/>

    <connection from="e1" to="e2" fromLane="0" toLane="0" via=":b_0_0" dir="s" state="M"/>

    <connection from=":b_0" to="e2" fromLane="0" toLane="0" dir="s" state="M"/>

</net>
