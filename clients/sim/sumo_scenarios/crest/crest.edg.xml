<edges>
  <edge id="road" from="start" to="end" numLanes="1" speed="20"/>
</edges>
