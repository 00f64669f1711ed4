<edges>
  <edge id="main-in" from="west" to="junction" numLanes="1" speed="16" priority="2"/>
  <edge id="main-out" from="junction" to="east" numLanes="1" speed="16" priority="2"/>
  <edge id="side" from="south" to="junction" numLanes="1" speed="14" priority="1"/>
</edges>
