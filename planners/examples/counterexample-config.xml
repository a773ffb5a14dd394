<?xml version="1.0" ?>
<root>
	<algorithm>
		<use_cardinal>true</use_cardinal>
		<use_disjoint_splitting>false</use_disjoint_splitting>
		<hlh_type>0</hlh_type>
		<connectedness>3</connectedness>
		<agent_size>0.3535534</agent_size>
		<timelimit>30</timelimit>
		<precision>1e-07</precision>
		<focal_weight>1</focal_weight>
	</algorithm>
</root>
