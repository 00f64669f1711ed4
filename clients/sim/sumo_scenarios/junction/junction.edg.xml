<edges>
  <edge id="minor-in" from="south" to="centre" numLanes="1" speed="12" priority="1"/>
  <edge id="minor-out" from="centre" to="north" numLanes="1" speed="12" priority="1"/>
  <edge id="west-in" from="west" to="centre" numLanes="1" speed="14" priority="2"/>
  <edge id="east-out" from="centre" to="east" numLanes="1" speed="14" priority="2"/>
  <edge id="east-in" from="east" to="centre" numLanes="1" speed="14" priority="2"/>
  <edge id="west-out" from="centre" to="west" numLanes="1" speed="14" priority="2"/>
</edges>
