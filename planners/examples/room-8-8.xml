<?xml version="1.0" ?>
<root>
	<map>
		<width>8</width>
		<height>8</height>
		<grid>
			<row>0 0 0 0 0 0 0 0</row>
			<row>0 0 0 0 0 0 0 0</row>
			<row>0 0 0 0 0 0 0 0</row>
			<row>1 1 1 0 0 1 1 1</row>
			<row>0 0 0 0 0 0 0 0</row>
			<row>0 0 0 0 1 0 0 0</row>
			<row>0 0 0 0 1 0 0 0</row>
			<row>0 0 0 0 1 0 0 0</row>
		</grid>
	</map>
</root>
