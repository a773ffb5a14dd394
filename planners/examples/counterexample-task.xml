<?xml version="1.0" ?>
<root>
    <agent start_id="4" goal_id="6"/>
    <agent start_id="5" goal_id="5"/>
    <agent start_id="1" goal_id="3"/>
    <agent start_id="0" goal_id="1"/>
</root>
