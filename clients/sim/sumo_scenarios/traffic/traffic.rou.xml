<routes>
  <!-- Two lanes of Krauss traffic (sigma 0.5) ahead of, beside and behind the ego, and a
       queue: both lanes are blocked 560 m down the road, so the traffic ahead stops there and
       the ego must stop behind it. The others keep their lanes (a cut-in is outside the
       single-lane model: the planner would warn of an unexpected participant). -->
  <vType id="car" accel="2.6" decel="4.5" emergencyDecel="8" sigma="0.5" length="4.5"
         minGap="2.5" maxSpeed="16" speedDev="0.1"
         lcStrategic="-1" lcSpeedGain="0" lcKeepRight="0" lcCooperative="0"/>
  <vType id="ego" accel="3" decel="5" emergencyDecel="8" sigma="0" length="4.5" minGap="2.0"
         maxSpeed="20"/>
  <vType id="block" accel="2.6" decel="4.5" sigma="0" length="4.5" maxSpeed="20"/>
  <route id="r" edges="road"/>
  <vehicle id="block-0" type="block" route="r" depart="0" departLane="0" departPos="580"
           departSpeed="0">
    <stop lane="road_0" endPos="580" duration="100000"/>
  </vehicle>
  <vehicle id="block-1" type="block" route="r" depart="0" departLane="1" departPos="580"
           departSpeed="0">
    <stop lane="road_1" endPos="580" duration="100000"/>
  </vehicle>
  <vehicle id="ahead-0" type="car" route="r" depart="0" departLane="0" departPos="70" departSpeed="11"/>
  <vehicle id="ahead-1" type="car" route="r" depart="0" departLane="0" departPos="130" departSpeed="12"/>
  <vehicle id="ahead-2" type="car" route="r" depart="0" departLane="0" departPos="200" departSpeed="13"/>
  <vehicle id="beside-0" type="car" route="r" depart="0" departLane="1" departPos="25" departSpeed="11"/>
  <vehicle id="beside-1" type="car" route="r" depart="0" departLane="1" departPos="90" departSpeed="13"/>
  <vehicle id="ego" type="ego" route="r" depart="0" departLane="0" departPos="20" departSpeed="10"/>
  <flow id="behind-0" type="car" route="r" begin="2" end="40" period="4" departLane="0"
        departPos="0" departSpeed="max"/>
  <flow id="behind-1" type="car" route="r" begin="1" end="40" period="3" departLane="1"
        departPos="0" departSpeed="max"/>
</routes>
