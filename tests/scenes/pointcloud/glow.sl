/* An ambient light that bakes a pattern of world position into a point cloud (bake = 1)
 * or reads it back with texture3d (bake = 0): the tests compare the two renders. */
light glow(float bake = 1; string cloud = "glow.ptc")
{
    normal Nf = normalize(Ns);
    if (bake == 1) {
        point W = transform("world", Ps);
        Cl = color(0.5 + 0.5 * sin(3 * xcomp(W)), 0.5 + 0.5 * cos(2 * ycomp(W)), 0.25);
        bake3d(cloud, "", Ps, Nf, "Cl", Cl);
    } else {
        texture3d(cloud, Ps, Nf, "Cl", Cl);
    }
}
