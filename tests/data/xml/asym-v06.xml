<?xml version="1.0"?>
<!-- The asymmetric scene in the Mitsuba 0.6 dialect (camelCase names, <lookAt>, <srgb>,
     <spectrum>), with a mirrored camera (scale x = -1, a common 0.x idiom), the fov along y,
     a glass ball and a constant sky; asym-mirror.xml is its Mitsuba 3 twin. -->
<scene version="0.6.0">
    <integrator type="path">
        <integer name="maxDepth" value="6"/>
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="30"/>
        <string name="fovAxis" value="y"/>
        <transform name="toWorld">
            <scale x="-1"/>
            <lookAt origin="0.3, -5, 2" target="0, 0, 0.8" up="0, 0, 1"/>
        </transform>
        <sampler type="independent">
            <integer name="sampleCount" value="16"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="48"/>
            <integer name="height" value="32"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <bsdf type="twosided" id="grey">
        <bsdf type="diffuse">
            <spectrum name="reflectance" value="0.7"/>
        </bsdf>
    </bsdf>
    <shape type="rectangle">
        <transform name="toWorld">
            <scale value="3"/>
        </transform>
        <ref id="grey"/>
    </shape>
    <shape type="rectangle">
        <transform name="toWorld">
            <scale value="3"/>
            <rotate x="1" angle="90"/>
            <translate x="0" y="2" z="2"/>
        </transform>
        <ref id="grey"/>
    </shape>
    <shape type="cube">
        <transform name="toWorld">
            <scale value="0.5"/>
            <rotate z="1" angle="30"/>
            <translate x="-1.2" y="0.2" z="0.5"/>
        </transform>
        <bsdf type="twosided">
            <bsdf type="diffuse">
                <srgb name="reflectance" value="#c83020"/>
            </bsdf>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="0.4" y="-0.8" z="0.6"/>
        <float name="radius" value="0.6"/>
        <bsdf type="dielectric">
            <float name="intIOR" value="1.5"/>
            <string name="extIOR" value="air"/>
        </bsdf>
    </shape>
    <shape type="disk">
        <transform name="toWorld">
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
