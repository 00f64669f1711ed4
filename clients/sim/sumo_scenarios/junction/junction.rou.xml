<routes>
  <!-- The ego comes up the minor road toward the priority junction 100 m ahead; buildings on
       both near corners hide the major road (crossings.json: how far up it the ego sees).
       The major road's traffic drives at its limit and yields to nobody, not even to a
       vehicle already in the junction (jmIgnoreJunctionFoeProb). left-1 emerges from behind
       the left corner as an ego at 12 m/s would reach the junction; right-1 follows from the
       right. -->
  <vType id="major" accel="2.6" decel="4.5" emergencyDecel="8" sigma="0" length="4.5"
         minGap="2.5" maxSpeed="14" speedFactor="1" speedDev="0"
         jmIgnoreJunctionFoeProb="1"/>
  <vType id="ego" accel="3" decel="5" emergencyDecel="8" sigma="0" length="4.5" minGap="2.0"
         maxSpeed="20"/>
  <route id="up" edges="minor-in minor-out"/>
  <route id="eastward" edges="west-in east-out"/>
  <route id="westward" edges="east-in west-out"/>
  <vehicle id="right-0" type="major" route="westward" depart="0" departPos="60" departSpeed="max"/>
  <vehicle id="left-0" type="major" route="eastward" depart="0" departPos="62" departSpeed="max"/>
  <vehicle id="left-1" type="major" route="eastward" depart="1.4" departSpeed="max"/>
  <vehicle id="ego" type="ego" route="up" depart="4" departPos="16.8" departSpeed="12"/>
  <vehicle id="right-1" type="major" route="westward" depart="4.1" departSpeed="max"/>
  <vehicle id="left-2" type="major" route="eastward" depart="14.9" departSpeed="max"/>
</routes>
