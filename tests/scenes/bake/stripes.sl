/* Bakes a pattern of (s, t) into a 2-D bake file (bake = 1), or reads the texture made from it
 * (bake = 0): the tests compare the two renders. */
surface stripes(float bake = 1; string file = "stripes.bake"; string map = "stripes.tex")
{
    color c;
    if (bake == 1) {
        c = color(0.5 + 0.5 * sin(12 * s), t, 0.25);
        bake(file, s, t, c);
    } else {
        c = color texture(map, s, t);
    }
    Ci = c;
    Oi = 1;
}
