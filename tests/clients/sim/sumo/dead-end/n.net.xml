<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-18T04:55:25.334494+00:00 by Eclipse SUMO netconvert 1.28.0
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

    <location netOffset="0.00,150.00" convBoundary="0.00,0.00,900.00,300.00" origBoundary="0.00,-150.00,900.00,150.00" projParameter="!"/>

    <edge id=":n1_0" function="internal">
        <lane id=":n1_0_0" index="0" speed="6.51" length="9.03" shape="201.60,139.60 201.95,142.05 203.00,143.80 204.75,144.85 207.20,145.20"/>
    </edge>
    <edge id=":n1_1" function="internal">
        <lane id=":n1_1_0" index="0" speed="20.00" length="11.20" shape="196.00,148.40 207.20,148.40"/>
    </edge>
    <edge id=":n2_0" function="internal">
        <lane id=":n2_0_0" index="0" speed="20.00" length="0.10" shape="208.00,145.20 208.00,145.20"/>
        <lane id=":n2_0_1" index="1" speed="20.00" length="0.10" shape="208.00,148.40 208.00,148.40"/>
    </edge>
    <edge id=":n3_0" function="internal">
        <lane id=":n3_0_0" index="0" speed="6.51" length="9.03" shape="398.40,154.00 398.75,151.55 399.80,149.80 401.55,148.75 404.00,148.40"/>
    </edge>
    <edge id=":n3_1" function="internal">
        <lane id=":n3_1_0" index="0" speed="20.00" length="11.77" shape="392.80,145.20 396.30,145.70 398.71,146.80 400.96,147.90 404.00,148.40"/>
    </edge>
    <edge id=":n4_0" function="internal">
        <lane id=":n4_0_0" index="0" speed="20.00" length="0.40" shape="405.00,148.40 405.12,148.40 405.20,148.41 405.28,148.42 405.40,148.45"/>
    </edge>
    <edge id=":n5_0" function="internal">
        <lane id=":n5_0_0" index="0" speed="20.00" length="0.40" shape="560.01,188.35 560.12,188.38 560.20,188.39 560.29,188.40 560.41,188.40"/>
    </edge>

    <edge id="e0" from="n0" to="n1" priority="3">
        <lane id="e0_0" index="0" speed="20.00" length="196.00" shape="0.00,148.40 196.00,148.40"/>
    </edge>
    <edge id="e1" from="n1" to="n2" priority="3">
        <lane id="e1_0" index="0" speed="20.00" length="0.80" shape="207.20,145.20 208.00,145.20"/>
        <lane id="e1_1" index="1" speed="20.00" length="0.80" shape="207.20,148.40 208.00,148.40"/>
    </edge>
    <edge id="e2" from="n2" to="n3" priority="3">
        <lane id="e2_0" index="0" speed="20.00" length="184.80" shape="208.00,145.20 392.80,145.20"/>
        <lane id="e2_1" index="1" speed="20.00" length="184.80" shape="208.00,148.40 392.80,148.40"/>
    </edge>
    <edge id="e3" from="n3" to="n4" priority="3">
        <lane id="e3_0" index="0" speed="20.00" length="1.00" shape="404.00,148.40 405.00,148.40"/>
    </edge>
    <edge id="e4" from="n4" to="n5" priority="3">
        <lane id="e4_0" index="0" speed="20.00" length="159.67" shape="405.40,148.45 560.01,188.35"/>
    </edge>
    <edge id="e5" from="n5" to="n6" priority="3">
        <lane id="e5_0" index="0" speed="20.00" length="339.59" shape="560.41,188.40 900.00,188.40"/>
    </edge>
    <edge id="side1" from="s1" to="n1" priority="1">
        <lane id="side1_0" index="0" speed="14.00" length="139.60" shape="201.60,0.00 201.60,139.60"/>
    </edge>
    <edge id="side3" from="s3" to="n3" priority="1">
        <lane id="side3_0" index="0" speed="14.00" length="146.00" shape="398.40,300.00 398.40,154.00"/>
    </edge>

    <junction id="n0" type="dead_end" x="0.00" y="150.00" incLanes="" intLanes="" shape="0.00,150.00 0.00,146.80"/>
    <junction id="n1" type="priority" x="200.00" y="150.00" incLanes="side1_0 e0_0" intLanes=":n1_0_0 :n1_1_0" shape="207.20,150.00 207.20,143.60 204.98,143.16 204.20,142.60 203.64,141.82 203.31,140.82 203.20,139.60 200.00,139.60 199.89,141.80 199.56,143.60 199.00,145.00 198.22,146.00 197.22,146.60 196.00,146.80 196.00,150.00">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="n2" type="priority" x="208.00" y="150.00" incLanes="e1_0 e1_1" intLanes=":n2_0_0 :n2_0_1" shape="208.00,150.00 208.00,143.60 208.00,150.00">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="n3" type="priority" x="400.00" y="150.00" incLanes="side3_0 e2_0 e2_1" intLanes=":n3_0_0 :n3_1_0" shape="396.80,154.00 400.00,154.00 400.44,151.78 401.00,151.00 401.78,150.44 402.78,150.11 404.00,150.00 404.00,146.80 401.55,146.56 399.80,145.97 397.00,144.43 395.25,143.84 392.80,143.60 392.80,150.00 395.02,150.44 395.80,151.00 396.36,151.78 396.69,152.78">
        <request index="0" response="10" foes="10" cont="0"/>
        <request index="1" response="00" foes="01" cont="0"/>
    </junction>
    <junction id="n4" type="priority" x="405.00" y="150.00" incLanes="e3_0" intLanes=":n4_0_0" shape="405.00,150.00 405.80,146.90 405.51,146.83 405.40,146.81 405.30,146.80 405.17,146.80 405.00,146.80">
        <request index="0" response="0" foes="0" cont="0"/>
    </junction>
    <junction id="n5" type="priority" x="560.00" y="190.00" incLanes="e4_0" intLanes=":n5_0_0" shape="560.41,190.00 560.41,186.80 559.61,189.90 559.90,189.97 560.00,189.99 560.11,190.00 560.23,190.00">
        <request index="0" response="0" foes="0" cont="0"/>
    </junction>
    <junction id="n6" type="dead_end" x="900.00" y="190.00" incLanes="e5_0" intLanes="" shape="900.00,186.80 900.00,190.00"/>
    <junction id="s1" type="dead_end" x="200.00" y="0.00" incLanes="" intLanes="" shape="200.00,0.00 203.20,0.00"/>
    <junction id="s3" type="dead_end" x="400.00" y="300.00" incLanes="" intLanes="" shape="400.00,300.00 396.80,300.00"/>

    <connection from="e0" to="e1" fromLane="0" toLane="1" via=":n1_1_0" dir="s" state="M"/>
    <connection from="e1" to="e2" fromLane="0" toLane="0" via=":n2_0_0" dir="s" state="M"/>
    <connection from="e1" to="e2" fromLane="1" toLane="1" via=":n2_0_1" dir="s" state="M"/>
    <connection from="e2" to="e3" fromLane="0" toLane="0" via=":n3_1_0" dir="s" state="M"/>
    <connection from="e3" to="e4" fromLane="0" toLane="0" via=":n4_0_0" dir="s" state="M"/>
    <connection from="e4" to="e5" fromLane="0" toLane="0" via=":n5_0_0" dir="s" state="M"/>
    <connection from="side1" to="e1" fromLane="0" toLane="0" via=":n1_0_0" dir="r" state="M"/>
    <connection from="side3" to="e3" fromLane="0" toLane="0" via=":n3_0_0" dir="l" state="m"/>

    <connection from=":n1_0" to="e1" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":n1_1" to="e1" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":n2_0" to="e2" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":n2_0" to="e2" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":n3_0" to="e3" fromLane="0" toLane="0" dir="l" state="M"/>
    <connection from=":n3_1" to="e3" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":n4_0" to="e4" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":n5_0" to="e5" fromLane="0" toLane="0" dir="s" state="M"/>

</net>
