<edges>
  <edge id="e1" from="a" to="j" numLanes="1" speed="15" priority="3"/>
  <edge id="e2" from="j" to="b" numLanes="1" speed="15" priority="3"/>
  <edge id="ns" from="n" to="j" numLanes="4" speed="15" priority="1"/>
  <edge id="jn" from="j" to="n" numLanes="4" speed="15" priority="1"/>
  <edge id="sn" from="s" to="j" numLanes="4" speed="15" priority="1"/>
  <edge id="js" from="j" to="s" numLanes="4" speed="15" priority="1"/>
</edges>
