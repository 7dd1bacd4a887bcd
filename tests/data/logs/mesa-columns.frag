#version 330
#define TINT   vec4(  1.0,0.5 ,  0.25, 1.0 )
#define SCALE(x)  ((x) *  2.0)
out vec4 color;
void main() {
    color = vec4(missing);
	color = color + vec4(tabbed);
  /* note */  color =   color * vec4(commented);
  color = TINT + vec4(SCALE(1.0)) + vec4(after_macros);
  color = vec4(1.0); /* a comment
     that spans */  color = vec4(after_comment);
}
