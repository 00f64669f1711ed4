<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-18T04:28:08.083520+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="merge.nod.xml"/>
        <edge-files value="merge.edg.xml"/>
    </input>

    <output>
        <output-file value="merge.net.xml"/>
    </output>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,200.00" convBoundary="0.00,0.00,700.00,200.00" origBoundary="0.00,-200.00,700.00,0.00" projParameter="!"/>

    <edge id=":junction_0" function="internal">
        <lane id=":junction_0_0" index="0" speed="6.51" length="9.03" shape="301.60,192.80 301.95,195.25 303.00,197.00 304.75,198.05 307.20,198.40"/>
    </edge>
    <edge id=":junction_1" function="internal">
        <lane id=":junction_1_0" index="0" speed="16.00" length="11.20" shape="296.00,198.40 307.20,198.40"/>
    </edge>

    <edge id="main-in" from="west" to="junction" priority="2">
        <lane id="main-in_0" index="0" speed="16.00" length="296.00" shape="0.00,198.40 296.00,198.40"/>
    </edge>
    <edge id="main-out" from="junction" to="east" priority="2">
        <lane id="main-out_0" index="0" speed="16.00" length="392.80" shape="307.20,198.40 700.00,198.40"/>
    </edge>
    <edge id="side" from="south" to="junction" priority="1">
        <lane id="side_0" index="0" speed="14.00" length="192.80" shape="301.60,0.00 301.60,192.80"/>
    </edge>

    <junction id="east" type="dead_end" x="700.00" y="200.00" incLanes="main-out_0" intLanes="" shape="700.00,196.80 700.00,200.00"/>
    <junction id="junction" type="priority" x="300.00" y="200.00" incLanes="side_0 main-in_0" intLanes=":junction_0_0 :junction_1_0" shape="307.20,200.00 307.20,196.80 304.98,196.36 304.20,195.80 303.64,195.02 303.31,194.02 303.20,192.80 300.00,192.80 299.56,195.02 299.00,195.80 298.22,196.36 297.22,196.69 296.00,196.80 296.00,200.00">
        <request index="0" response="10" foes="10" cont="0"/>
        <request index="1" response="00" foes="01" cont="0"/>
    </junction>
    <junction id="south" type="dead_end" x="300.00" y="0.00" incLanes="" intLanes="" shape="300.00,0.00 303.20,0.00"/>
    <junction id="west" type="dead_end" x="0.00" y="200.00" incLanes="" intLanes="" shape="0.00,200.00 0.00,196.80"/>

    <connection from="main-in" to="main-out" fromLane="0" toLane="0" via=":junction_1_0" dir="s" state="M"/>
    <connection from="side" to="main-out" fromLane="0" toLane="0" via=":junction_0_0" dir="r" state="m"/>

    <connection from=":junction_0" to="main-out" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":junction_1" to="main-out" fromLane="0" toLane="0" dir="s" state="M"/>

</net>
