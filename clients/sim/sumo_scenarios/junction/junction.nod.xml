<nodes>
  <!-- A minor road (south to north) crosses a major one (west to east, both ways) at a
       priority junction: the major road's traffic has right of way. -->
  <node id="south" x="0" y="-120"/>
  <node id="centre" x="0" y="0" type="priority"/>
  <node id="north" x="0" y="60"/>
  <node id="west" x="-160" y="0"/>
  <node id="east" x="160" y="0"/>
</nodes>
