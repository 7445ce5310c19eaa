// Reference mesh for fluid/tests/gmsh.rs: the rectangle [0,2]x[0,1] with a circular hole of
// radius 0.2 centred at (0.5,0.5). hole_ascii.msh and hole_binary.msh were produced from this
// directory with gmsh 4.15.2 from PyPI (`pip install gmsh==4.15.2`) by
//   gmsh hole.geo -2 -format msh41 -o hole_ascii.msh
//   gmsh hole.geo -2 -format msh41 -bin -o hole_binary.msh
// (`-bin` sets Mesh.Binary=1.)
h = 0.1;
Point(1) = {0, 0, 0, h};
Point(2) = {2, 0, 0, h};
Point(3) = {2, 1, 0, h};
Point(4) = {0, 1, 0, h};
Point(5) = {0.5, 0.5, 0, h};
Point(6) = {0.7, 0.5, 0, h/2};
Point(7) = {0.5, 0.7, 0, h/2};
Point(8) = {0.3, 0.5, 0, h/2};
Point(9) = {0.5, 0.3, 0, h/2};
Line(1) = {1, 2};
Line(2) = {2, 3};
Line(3) = {3, 4};
Line(4) = {4, 1};
Circle(5) = {6, 5, 7};
Circle(6) = {7, 5, 8};
Circle(7) = {8, 5, 9};
Circle(8) = {9, 5, 6};
Curve Loop(1) = {1, 2, 3, 4};
Curve Loop(2) = {5, 6, 7, 8};
Plane Surface(1) = {1, 2};
Physical Curve("Bottom") = {1};
Physical Curve("Right") = {2};
Physical Curve("Top") = {3};
Physical Curve("Left") = {4};
Physical Curve("Cylinder") = {5, 6, 7, 8};
Physical Surface("fluid") = {1};
