// the opaque pass's three targets: the frame, the copy the water refracts, and the eye depth
// the water's thickness is measured against (so no copy is made between the two passes)
layout(location = 0) out vec4 frag;
layout(location = 1) out vec4 frag_copy;
layout(location = 2) out float frag_eye;
