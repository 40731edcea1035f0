<?xml version="1.0"?>
<!-- One of each BSDF, texture and emitter of vmlab's scene format, for the translation tests:
     tests/test_mitsuba_xml.py checks the TOML each becomes. -->
<scene version="3.0.0">
    <integrator type="path">
        <integer name="max_depth" value="8"/>
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="50"/>
        <transform name="to_world">
            <lookat origin="0, -6, 2" target="0, 0, 0.5" up="0, 0, 1"/>
        </transform>
        <film type="hdrfilm">
            <integer name="width" value="32"/>
            <integer name="height" value="32"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <texture type="checkerboard" id="checks">
        <float name="color0" value="0.9"/>
        <rgb name="color1" value="0.1, 0.1, 0.3"/>
        <transform name="to_uv">
            <scale value="8"/>
            <translate x="0.5"/>
        </transform>
    </texture>
    <bsdf type="conductor" id="gold">
        <string name="material" value="Au"/>
    </bsdf>
    <bsdf type="roughconductor" id="rough-metal">
        <rgb name="eta" value="0.2, 0.9, 1.1"/>
        <rgb name="k" value="3.9, 2.4, 2.2"/>
        <string name="distribution" value="ggx"/>
        <float name="alpha_u" value="0.05"/>
        <float name="alpha_v" value="0.3"/>
    </bsdf>
    <bsdf type="plastic" id="coated">
        <rgb name="diffuse_reflectance" value="0.1, 0.2, 0.5"/>
        <float name="int_ior" value="1.9"/>
        <boolean name="nonlinear" value="true"/>
    </bsdf>
    <bsdf type="roughplastic" id="rough-coated">
        <string name="distribution" value="beckmann"/>
        <float name="alpha" value="0.2"/>
    </bsdf>
    <bsdf type="dielectric" id="tinted-glass">
        <string name="int_ior" value="water"/>
        <rgb name="specular_transmittance" value="0.9, 0.8, 0.7"/>
    </bsdf>
    <bsdf type="roughdielectric" id="frosted">
        <string name="ext_ior" value="vacuum"/>
        <float name="alpha" value="0.3"/>
    </bsdf>
    <bsdf type="thindielectric" id="pane"/>
    <bsdf type="diffuse" id="bare"/>
    <bsdf type="twosided" id="both">
        <bsdf type="diffuse">
            <texture type="bitmap" name="reflectance">
                <string name="filename" value="checker.png"/>
                <boolean name="raw" value="false"/>
                <string name="filter_type" value="nearest"/>
                <transform name="to_uv">
                    <scale x="4" y="2"/>
                </transform>
            </texture>
        </bsdf>
    </bsdf>
    <bsdf type="twosided" id="two-faced">
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.8, 0.2, 0.2"/>
        </bsdf>
        <bsdf type="diffuse">
            <ref name="reflectance" id="checks"/>
        </bsdf>
    </bsdf>
    <shape type="sphere">
        <point name="center" x="0" y="0" z="3"/>
        <float name="radius" value="0.2"/>
        <ref id="bare"/>
        <emitter type="area">
            <rgb name="radiance" value="3"/>
        </emitter>
    </shape>
    <shape type="rectangle"><transform name="to_world"><scale value="4"/></transform><ref id="both"/></shape>
    <shape type="cube"><transform name="to_world"><scale value="0.3"/><translate x="-2" z="0.3"/></transform><ref id="gold"/></shape>
    <shape type="cube"><transform name="to_world"><scale value="0.3"/><translate x="-1" z="0.3"/></transform><ref id="rough-metal"/></shape>
    <shape type="cube"><transform name="to_world"><scale value="0.3"/><translate x="0" z="0.3"/></transform><ref id="coated"/></shape>
    <shape type="cube"><transform name="to_world"><scale value="0.3"/><translate x="1" z="0.3"/></transform><ref id="rough-coated"/></shape>
    <shape type="sphere"><point name="center" x="-2" y="-1" z="0.3"/><float name="radius" value="0.3"/><ref id="tinted-glass"/></shape>
    <shape type="sphere"><point name="center" x="-1" y="-1" z="0.3"/><float name="radius" value="0.3"/><ref id="frosted"/></shape>
    <shape type="rectangle"><transform name="to_world"><scale value="0.3"/><rotate x="1" angle="90"/><translate y="-1" z="0.3"/></transform><ref id="pane"/></shape>
    <shape type="disk"><transform name="to_world"><scale value="0.3"/><translate x="2" z="0.01"/></transform><ref id="two-faced"/></shape>
    <emitter type="spot">
        <transform name="to_world">
            <lookat origin="0, 0, 3" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <rgb name="intensity" value="20"/>
        <float name="cutoff_angle" value="30"/>
        <float name="beam_width" value="20"/>
    </emitter>
    <emitter type="directional">
        <transform name="to_world">
            <rotate x="1" angle="180"/>
        </transform>
        <rgb name="irradiance" value="2"/>
    </emitter>
    <emitter type="envmap">
        <string name="filename" value="sky.exr"/>
        <float name="scale" value="0.5"/>
        <transform name="to_world">
            <rotate x="1" angle="90"/>
        </transform>
    </emitter>
    <emitter type="point">
        <transform name="to_world">
            <translate x="1" y="2" z="3"/>
        </transform>
        <rgb name="intensity" value="4"/>
    </emitter>
</scene>
