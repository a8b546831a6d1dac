#version 330 core
// pegtwin's forward-pass fragment shader (replaces pyrender's PBR mesh.frag, which costs
// about 1 us per pixel in llvmpipe).  Uniform names are pyrender's, so its lighting code
// binds them unchanged.  It lights with the first directional light (the key, with an
// optional shadow map read with one hardware depth-compare tap), the first
// point light (the fill, as a distant light) and a sky/ground hemisphere ambient;
// Blinn-Phong specular whose sharpness follows the material's roughness; gamma 2.0.
struct DirectionalLight {
    vec3 color;
    float intensity;
    vec3 direction;
#ifdef DIRECTIONAL_LIGHT_SHADOWS
    sampler2DShadow shadow_map;
    mat4 light_matrix;
#endif
};

struct PointLight {
    vec3 color;
    float intensity;
    float range;
    vec3 position;
};

struct Material {
    vec3 emissive_factor;
    vec4 base_color_factor;
    float metallic_factor;
    float roughness_factor;
};

uniform Material material;
uniform DirectionalLight directional_lights[MAX_DIRECTIONAL_LIGHTS];
uniform int n_directional_lights;
uniform PointLight point_lights[MAX_POINT_LIGHTS];
uniform int n_point_lights;
uniform vec3 cam_pos;
uniform vec3 ambient_light;

in vec3 frag_position;
in vec3 frag_normal;
in vec4 color_multiplier;

out vec4 frag_color;

const float INV_PI = 0.3183098861837907;

#ifdef DIRECTIONAL_LIGHT_SHADOWS
float lit_fraction(float ndl)
{
    vec4 pc = directional_lights[0].light_matrix * vec4(frag_position, 1.0);
    vec3 lc = pc.xyz / pc.w * 0.5 + 0.5;
    if (lc.z >= 1.0) {
        return 1.0;
    }
    // One tap: the texture's linear filter blends four depth comparisons (2x2 PCF), and a
    // shadow texel is about a pixel at the default framing.  Each extra tap costs ~8 ms a
    // frame in llvmpipe.  Bias grows as the surface turns away from the light.
    float bias = 0.0006 + 0.0024 * (1.0 - ndl);
    return texture(directional_lights[0].shadow_map, vec3(lc.xy, lc.z - bias));
}
#endif

void main()
{
    vec3 n = normalize(frag_normal);
    vec3 v = normalize(cam_pos - frag_position);
    vec3 albedo = material.base_color_factor.rgb * color_multiplier.rgb;
    float rough = clamp(material.roughness_factor, 0.05, 1.0);
    float shininess = exp2(9.0 * (1.0 - rough) + 1.0);
    float ks = 0.35 * (1.0 - rough) * (1.0 - rough) + 0.02;

    // hemisphere ambient: sky from above, a darker warm bounce from below
    float up = 0.5 + 0.5 * n.y;
    vec3 color = albedo * ambient_light * mix(vec3(0.55, 0.5, 0.45), vec3(1.1, 1.12, 1.2), up);

    if (n_directional_lights > 0) {
        vec3 l = -directional_lights[0].direction;
        float ndl = max(dot(n, l), 0.0);
        vec3 radiance = directional_lights[0].color * directional_lights[0].intensity;
        vec3 direct = albedo * INV_PI * radiance * ndl;
        if (rough < 0.99) {  // uniform per draw: fully rough materials (the floor) skip the highlight
            vec3 h = normalize(l + v);
            float spec = ks * pow(max(dot(n, h), 0.0), shininess) * (shininess + 8.0) * 0.125 * INV_PI;
            direct += spec * radiance * ndl;
        }
#ifdef DIRECTIONAL_LIGHT_SHADOWS
        if (ndl > 0.0) {
            direct *= lit_fraction(ndl);
        }
#endif
        color += direct;
    }
    if (n_point_lights > 0) {
        // The fill light, from the direction of its position seen from the origin and without
        // falloff: at the camera's distance that looks the same and costs a dot product.
        vec3 l = normalize(point_lights[0].position);
        float ndl = max(dot(n, l), 0.0);
        color += albedo * INV_PI * point_lights[0].color * point_lights[0].intensity * ndl;
    }
    color += material.emissive_factor;
    // Gamma 2.0 (sqrt) instead of pyrender's pow(1/2.2): a third of this shader's cost in llvmpipe.
    frag_color = vec4(sqrt(clamp(color, 0.0, 1.0)), material.base_color_factor.a * color_multiplier.a);
}
