<?xml version="1.0"?>
<!-- Mitsuba 3 twin of asym-v06.xml (the same scene in 3.x names), the reference Mitsuba loads. -->
<scene version="3.0.0">
    <integrator type="path">
        <integer name="max_depth" value="6"/>
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="30"/>
        <string name="fov_axis" value="y"/>
        <transform name="to_world">
            <scale x="-1"/>
            <lookat origin="0.3, -5, 2" target="0, 0, 0.8" up="0, 0, 1"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="16"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="48"/>
            <integer name="height" value="32"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <bsdf type="twosided" id="grey">
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.7"/>
        </bsdf>
    </bsdf>
    <shape type="rectangle">
        <transform name="to_world">
            <scale value="3"/>
        </transform>
        <ref id="grey"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world">
            <scale value="3"/>
            <rotate x="1" angle="90"/>
            <translate x="0" y="2" z="2"/>
        </transform>
        <ref id="grey"/>
    </shape>
    <shape type="cube">
        <transform name="to_world">
            <scale value="0.5"/>
            <rotate z="1" angle="30"/>
            <translate x="-1.2" y="0.2" z="0.5"/>
        </transform>
        <bsdf type="twosided">
            <bsdf type="diffuse">
                <rgb name="reflectance" value="0.57758, 0.029557, 0.014444"/>
            </bsdf>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="0.4" y="-0.8" z="0.6"/>
        <float name="radius" value="0.6"/>
        <bsdf type="dielectric">
            <float name="int_ior" value="1.5"/>
            <string name="ext_ior" value="air"/>
        </bsdf>
    </shape>
    <shape type="disk">
        <transform name="to_world">
            <scale value="0.6"/>
            <rotate x="1" angle="180"/>
            <translate x="0.6" y="-0.3" z="3"/>
        </transform>
        <ref id="grey"/>
        <emitter type="area">
            <spectrum name="radiance" value="8"/>
        </emitter>
    </shape>
    <emitter type="constant">
        <rgb name="radiance" value="0.1, 0.15, 0.3"/>
    </emitter>
</scene>
