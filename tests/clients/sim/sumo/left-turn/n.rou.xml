<routes>
  <vType id="car" accel="3" decel="5" emergencyDecel="8" sigma="0" length="4.5" minGap="2.0" maxSpeed="20" lcStrategic="-1" lcSpeedGain="0" lcKeepRight="0" lcCooperative="0"/>
  <route id="r" edges="e1 e2"/>
  <route id="r2" edges="e2"/>
  <vehicle id="slow" type="car" route="r2" depart="0" departLane="2" departPos="5" departSpeed="3"/>
  <vehicle id="slow2" type="car" route="r" depart="0" departLane="2" departPos="150" departSpeed="4"/>
  <vehicle id="ego" type="car" route="r" depart="0" departLane="2" departPos="100" departSpeed="8"/>
</routes>
