<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-18T04:56:47.971046+00:00 by Eclipse SUMO netconvert 1.28.0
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

    <location netOffset="0.00,200.00" convBoundary="0.00,0.00,500.00,400.00" origBoundary="0.00,-200.00,500.00,200.00" projParameter="!"/>

    <edge id=":j_0" function="internal">
        <lane id=":j_0_0" index="0" speed="15.00" length="12.04" shape="188.80,204.00 188.80,192.80"/>
        <lane id=":j_0_1" index="1" speed="15.00" length="12.04" shape="188.80,204.00 189.30,200.61 190.40,198.40 191.50,196.19 192.00,192.80"/>
        <lane id=":j_0_2" index="2" speed="15.00" length="12.04" shape="192.00,204.00 192.50,200.61 193.60,198.40 194.70,196.19 195.20,192.80"/>
        <lane id=":j_0_3" index="3" speed="15.00" length="12.04" shape="192.00,204.00 193.00,200.44 195.20,198.40 197.40,196.36 198.40,192.80"/>
    </edge>
    <edge id=":j_4" function="internal">
        <lane id=":j_4_0" index="0" speed="10.16" length="23.50" shape="195.20,204.00 196.55,201.55 200.60,199.80 207.35,198.75 216.80,198.40"/>
    </edge>
    <edge id=":j_5" function="internal">
        <lane id=":j_5_0" index="0" speed="3.65" length="4.67" shape="198.40,204.00 199.20,202.80 200.00,202.40 200.80,202.80 201.60,204.00"/>
    </edge>
    <edge id=":j_6" function="internal">
        <lane id=":j_6_0" index="0" speed="6.51" length="9.03" shape="211.20,192.80 211.55,195.25 212.60,197.00 214.35,198.05 216.80,198.40"/>
    </edge>
    <edge id=":j_7" function="internal">
        <lane id=":j_7_0" index="0" speed="15.00" length="11.64" shape="208.00,192.80 208.50,196.19 209.60,198.40 210.70,200.61 211.20,204.00"/>
        <lane id=":j_7_1" index="1" speed="15.00" length="11.64" shape="204.80,192.80 205.30,196.19 206.40,198.40 207.50,200.61 208.00,204.00"/>
        <lane id=":j_7_2" index="2" speed="15.00" length="11.64" shape="201.60,192.80 202.10,196.19 203.20,198.40 204.30,200.61 204.80,204.00"/>
        <lane id=":j_7_3" index="3" speed="15.00" length="11.64" shape="201.60,192.80 201.60,204.00"/>
    </edge>
    <edge id=":j_11" function="internal">
        <lane id=":j_11_0" index="0" speed="3.65" length="4.67" shape="201.60,192.80 200.80,194.00 200.00,194.40 199.20,194.00 198.40,192.80"/>
    </edge>
    <edge id=":j_12" function="internal">
        <lane id=":j_12_0" index="0" speed="6.51" length="9.03" shape="183.20,198.40 185.65,198.05 187.40,197.00 188.45,195.25 188.80,192.80"/>
        <lane id=":j_12_1" index="1" speed="7.33" length="11.73" shape="183.20,198.40 187.05,198.05 189.80,197.00 191.45,195.25 192.00,192.80"/>
    </edge>
    <edge id=":j_14" function="internal">
        <lane id=":j_14_0" index="0" speed="15.00" length="33.60" shape="183.20,198.40 216.80,198.40"/>
    </edge>
    <edge id=":j_15" function="internal">
        <lane id=":j_15_0" index="0" speed="10.16" length="23.50" shape="183.20,198.40 192.65,198.75 199.40,199.80 203.45,201.55 204.80,204.00"/>
        <lane id=":j_15_1" index="1" speed="9.51" length="20.48" shape="183.20,198.40 191.25,198.75 197.00,199.80 200.45,201.55 201.60,204.00"/>
    </edge>
    <edge id=":n_0" function="internal">
        <lane id=":n_0_0" index="0" speed="3.65" length="4.67" shape="201.60,400.00 200.80,401.20 200.00,401.60 199.20,401.20 198.40,400.00"/>
    </edge>
    <edge id=":s_0" function="internal">
        <lane id=":s_0_0" index="0" speed="3.65" length="4.67" shape="198.40,0.00 199.20,-1.20 200.00,-1.60 200.80,-1.20 201.60,0.00"/>
    </edge>

    <edge id="e1" from="a" to="j" priority="3">
        <lane id="e1_0" index="0" speed="15.00" length="183.20" shape="0.00,198.40 183.20,198.40"/>
    </edge>
    <edge id="e2" from="j" to="b" priority="3">
        <lane id="e2_0" index="0" speed="15.00" length="283.20" shape="216.80,198.40 500.00,198.40"/>
    </edge>
    <edge id="jn" from="j" to="n" priority="1">
        <lane id="jn_0" index="0" speed="15.00" length="196.00" shape="211.20,204.00 211.20,400.00"/>
        <lane id="jn_1" index="1" speed="15.00" length="196.00" shape="208.00,204.00 208.00,400.00"/>
        <lane id="jn_2" index="2" speed="15.00" length="196.00" shape="204.80,204.00 204.80,400.00"/>
        <lane id="jn_3" index="3" speed="15.00" length="196.00" shape="201.60,204.00 201.60,400.00"/>
    </edge>
    <edge id="js" from="j" to="s" priority="1">
        <lane id="js_0" index="0" speed="15.00" length="192.80" shape="188.80,192.80 188.80,0.00"/>
        <lane id="js_1" index="1" speed="15.00" length="192.80" shape="192.00,192.80 192.00,0.00"/>
        <lane id="js_2" index="2" speed="15.00" length="192.80" shape="195.20,192.80 195.20,0.00"/>
        <lane id="js_3" index="3" speed="15.00" length="192.80" shape="198.40,192.80 198.40,0.00"/>
    </edge>
    <edge id="ns" from="n" to="j" priority="1">
        <lane id="ns_0" index="0" speed="15.00" length="196.00" shape="188.80,400.00 188.80,204.00"/>
        <lane id="ns_1" index="1" speed="15.00" length="196.00" shape="192.00,400.00 192.00,204.00"/>
        <lane id="ns_2" index="2" speed="15.00" length="196.00" shape="195.20,400.00 195.20,204.00"/>
        <lane id="ns_3" index="3" speed="15.00" length="196.00" shape="198.40,400.00 198.40,204.00"/>
    </edge>
    <edge id="sn" from="s" to="j" priority="1">
        <lane id="sn_0" index="0" speed="15.00" length="192.80" shape="211.20,0.00 211.20,192.80"/>
        <lane id="sn_1" index="1" speed="15.00" length="192.80" shape="208.00,0.00 208.00,192.80"/>
        <lane id="sn_2" index="2" speed="15.00" length="192.80" shape="204.80,0.00 204.80,192.80"/>
        <lane id="sn_3" index="3" speed="15.00" length="192.80" shape="201.60,0.00 201.60,192.80"/>
    </edge>

    <junction id="a" type="dead_end" x="0.00" y="200.00" incLanes="" intLanes="" shape="0.00,200.00 0.00,196.80"/>
    <junction id="b" type="dead_end" x="500.00" y="200.00" incLanes="e2_0" intLanes="" shape="500.00,196.80 500.00,200.00"/>
    <junction id="j" type="priority" x="200.00" y="200.00" incLanes="ns_0 ns_1 ns_2 ns_3 sn_0 sn_1 sn_2 sn_3 e1_0" intLanes=":j_0_0 :j_0_1 :j_0_2 :j_0_3 :j_4_0 :j_5_0 :j_6_0 :j_7_0 :j_7_1 :j_7_2 :j_7_3 :j_11_0 :j_12_0 :j_12_1 :j_14_0 :j_15_0 :j_15_1" shape="187.20,204.00 212.80,204.00 213.24,201.78 213.80,201.00 214.58,200.44 215.58,200.11 216.80,200.00 216.80,196.80 214.58,196.36 213.80,195.80 213.24,195.02 212.91,194.02 212.80,192.80 187.20,192.80 186.76,195.02 186.20,195.80 185.42,196.36 184.42,196.69 183.20,196.80 183.20,200.00 185.42,200.44 186.20,201.00 186.76,201.78 187.09,202.78">
        <request index="0"  response="11111000000000000" foes="11111100000000000" cont="0"/>
        <request index="1"  response="11111000000000000" foes="11111100000000000" cont="0"/>
        <request index="2"  response="11111000000000000" foes="11111100000000000" cont="0"/>
        <request index="3"  response="11111000000000000" foes="11111100000000000" cont="0"/>
        <request index="4"  response="11100011111000000" foes="11100011111000000" cont="0"/>
        <request index="5"  response="11000011110000000" foes="11000011110000000" cont="0"/>
        <request index="6"  response="00100000000000000" foes="00100000000010000" cont="0"/>
        <request index="7"  response="11100000000000000" foes="11100000000110000" cont="0"/>
        <request index="8"  response="11100000000000000" foes="11100000000110000" cont="0"/>
        <request index="9"  response="11100000000000000" foes="11100000000110000" cont="0"/>
        <request index="10" response="11100000000000000" foes="11100000000110000" cont="0"/>
        <request index="11" response="00000000000001111" foes="00000000000001111" cont="0"/>
        <request index="12" response="00000000000000000" foes="00000000000001111" cont="0"/>
        <request index="13" response="00000000000000000" foes="00000000000001111" cont="0"/>
        <request index="14" response="00000000000000000" foes="00000011111011111" cont="0"/>
        <request index="15" response="00000000000000000" foes="00000011110111111" cont="0"/>
        <request index="16" response="00000000000000000" foes="00000011110111111" cont="0"/>
    </junction>
    <junction id="n" type="priority" x="200.00" y="400.00" incLanes="jn_0 jn_1 jn_2 jn_3" intLanes=":n_0_0" shape="200.00,400.00 212.80,400.00 200.00,400.00">
        <request index="0" response="0" foes="0" cont="0"/>
    </junction>
    <junction id="s" type="priority" x="200.00" y="0.00" incLanes="js_0 js_1 js_2 js_3" intLanes=":s_0_0" shape="200.00,0.00 187.20,0.00 200.00,0.00">
        <request index="0" response="0" foes="0" cont="0"/>
    </junction>

    <connection from="e1" to="js" fromLane="0" toLane="0" via=":j_12_0" dir="r" state="M"/>
    <connection from="e1" to="js" fromLane="0" toLane="1" via=":j_12_1" dir="r" state="M"/>
    <connection from="e1" to="e2" fromLane="0" toLane="0" via=":j_14_0" dir="s" state="M"/>
    <connection from="e1" to="jn" fromLane="0" toLane="2" via=":j_15_0" dir="l" state="M"/>
    <connection from="e1" to="jn" fromLane="0" toLane="3" via=":j_15_1" dir="l" state="M"/>
    <connection from="jn" to="ns" fromLane="3" toLane="3" via=":n_0_0" dir="t" state="M"/>
    <connection from="js" to="sn" fromLane="3" toLane="3" via=":s_0_0" dir="t" state="M"/>
    <connection from="ns" to="js" fromLane="0" toLane="0" via=":j_0_0" dir="s" state="m"/>
    <connection from="ns" to="js" fromLane="0" toLane="1" via=":j_0_1" dir="s" state="m"/>
    <connection from="ns" to="js" fromLane="1" toLane="2" via=":j_0_2" dir="s" state="m"/>
    <connection from="ns" to="js" fromLane="1" toLane="3" via=":j_0_3" dir="s" state="m"/>
    <connection from="ns" to="e2" fromLane="2" toLane="0" via=":j_4_0" dir="l" state="m"/>
    <connection from="ns" to="jn" fromLane="3" toLane="3" via=":j_5_0" dir="t" state="m"/>
    <connection from="sn" to="e2" fromLane="0" toLane="0" via=":j_6_0" dir="r" state="m"/>
    <connection from="sn" to="jn" fromLane="1" toLane="0" via=":j_7_0" dir="s" state="m"/>
    <connection from="sn" to="jn" fromLane="2" toLane="1" via=":j_7_1" dir="s" state="m"/>
    <connection from="sn" to="jn" fromLane="3" toLane="2" via=":j_7_2" dir="s" state="m"/>
    <connection from="sn" to="jn" fromLane="3" toLane="3" via=":j_7_3" dir="s" state="m"/>
    <connection from="sn" to="js" fromLane="3" toLane="3" via=":j_11_0" dir="t" state="m"/>

    <connection from=":j_0" to="js" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":j_0" to="js" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":j_0" to="js" fromLane="2" toLane="2" dir="s" state="M"/>
    <connection from=":j_0" to="js" fromLane="3" toLane="3" dir="s" state="M"/>
    <connection from=":j_4" to="e2" fromLane="0" toLane="0" dir="l" state="M"/>
    <connection from=":j_5" to="jn" fromLane="0" toLane="3" dir="t" state="M"/>
    <connection from=":j_6" to="e2" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":j_7" to="jn" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":j_7" to="jn" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":j_7" to="jn" fromLane="2" toLane="2" dir="s" state="M"/>
    <connection from=":j_7" to="jn" fromLane="3" toLane="3" dir="s" state="M"/>
    <connection from=":j_11" to="js" fromLane="0" toLane="3" dir="t" state="M"/>
    <connection from=":j_12" to="js" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":j_12" to="js" fromLane="1" toLane="1" dir="r" state="M"/>
    <connection from=":j_14" to="e2" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":j_15" to="jn" fromLane="0" toLane="2" dir="l" state="M"/>
    <connection from=":j_15" to="jn" fromLane="1" toLane="3" dir="l" state="M"/>
    <connection from=":n_0" to="ns" fromLane="0" toLane="3" dir="t" state="M"/>
    <connection from=":s_0" to="sn" fromLane="0" toLane="3" dir="t" state="M"/>

</net>
