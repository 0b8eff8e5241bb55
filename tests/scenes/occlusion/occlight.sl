/* An ambient light dimmed by an occlusion map: Cl = intensity * (1 - occlusion). */
light occlight(
    float intensity = 1;
    string map = "";
    float samples = 64;
    float blur = 0;
    float bias = 0.01;
)
{
    Cl = intensity * (1 - occlusion(map, Ps, Ns, 0, "samples", samples, "blur", blur, "bias", bias));
}
