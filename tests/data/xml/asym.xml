<?xml version="1.0"?>
<!-- An asymmetric test scene (Mitsuba 3 dialect): a red cube left, a blue tube right, a mirror
     ball, a disk light and a point light; a wide film with the fov along the smaller axis. -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="light" value="8"/>
    <integrator type="path">
        <integer name="max_depth" value="6"/>
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <string name="fov_axis" value="smaller"/>
        <transform name="to_world">
            <lookat origin="0.3, -5, 2" target="0, 0, 0.8" up="0, 0, 1"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="48"/>
            <integer name="height" value="32"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <bsdf type="twosided" id="grey">
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.7, 0.7, 0.7"/>
        </bsdf>
    </bsdf>
    <bsdf type="twosided" id="red">
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.57758, 0.029557, 0.014444"/>
        </bsdf>
    </bsdf>
    <bsdf type="twosided" id="chrome">
        <bsdf type="conductor"/>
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
            <translate value="0, 2, 2"/>
        </transform>
        <ref id="grey"/>
    </shape>
    <shape type="cube">
        <transform name="to_world">
            <scale value="0.5"/>
            <rotate z="1" angle="30"/>
            <translate x="-1.2" y="0.2" z="0.5"/>
        </transform>
        <ref id="red"/>
    </shape>
    <shape type="cylinder">
        <point name="p0" x="1.2" y="0.3" z="0"/>
        <point name="p1" x="1.2" y="0.3" z="1.4"/>
        <float name="radius" value="0.35"/>
        <bsdf type="twosided">
            <bsdf type="diffuse">
                <rgb name="reflectance" value="0.1, 0.2, 0.7"/>
            </bsdf>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="0.1" y="-0.8" z="0.45"/>
        <float name="radius" value="0.45"/>
        <ref id="chrome"/>
    </shape>
    <shape type="disk">
        <transform name="to_world">
            <scale value="0.6"/>
            <rotate x="1" angle="180"/>
            <translate x="0.6" y="-0.3" z="3"/>
        </transform>
        <ref id="grey"/>
        <emitter type="area">
            <rgb name="radiance" value="$light"/>
        </emitter>
    </shape>
    <emitter type="point">
        <point name="position" x="-1.5" y="-1.5" z="2.2"/>
        <rgb name="intensity" value="3, 2.5, 2"/>
    </emitter>
</scene>
