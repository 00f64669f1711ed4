<nodes>
  <node id="west" x="0" y="0"/>
  <node id="junction" x="300" y="0" type="priority"/>
  <node id="east" x="700" y="0"/>
  <node id="south" x="300" y="-200"/>
</nodes>
