#version 330 core
// Copied unchanged from pyrender 0.1.45 (MIT): the shadow pass needs it beside our mesh shaders.

out vec4 frag_color;

void main()
{
    frag_color = vec4(1.0);
}
